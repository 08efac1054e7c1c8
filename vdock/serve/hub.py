"""Fans the service's cycles out to the stream clients, on the server's event loop.

The loop thread only signals "a new cycle" (one ``call_soon_threadsafe``); the
status JSON is made once per cycle and the annotated JPEG at most once per
cycle, in a worker thread and only while someone watches, whatever the number
of clients.  A slow client skips cycles rather than queueing them.
"""

from __future__ import annotations

import asyncio
import contextlib
from typing import Optional

import cv2

from vdock.runlog import json_text
from vdock.serve.service import DockingService, Refused
from vdock.vision.annotate import annotate

JPEG_QUALITY = 80


def status_bytes(status: dict) -> bytes:
    return json_text(status, separators=(",", ":")).encode()


def encode_view(view: tuple) -> Optional[bytes]:
    """The annotated camera image as JPEG (None before the first frame)."""
    image, det, feats, lines = view
    if image is None:
        return None
    ok, buf = cv2.imencode(".jpg", annotate(image, det, feats, lines), [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    return buf.tobytes() if ok else None


class Hub:
    def __init__(self, service: DockingService, max_clients: int):
        self.service = service
        self.max_clients = max_clients
        self.clients = 0
        self.closed = False
        self._aio: Optional[asyncio.AbstractEventLoop] = None
        self._event: Optional[asyncio.Event] = None
        self._text: tuple[int, bytes] = (-1, b"")
        self._jpeg: tuple[int, Optional[bytes]] = (-1, None)
        self._jpeg_lock: Optional[asyncio.Lock] = None

    async def start(self) -> None:
        self._aio = asyncio.get_running_loop()
        self._event = asyncio.Event()
        self._jpeg_lock = asyncio.Lock()
        self.service.listeners.append(self._notify)

    async def close(self) -> None:
        self.closed = True
        with contextlib.suppress(ValueError):
            self.service.listeners.remove(self._notify)
        self._wake()

    def _notify(self) -> None:  # the loop thread
        try:
            self._aio.call_soon_threadsafe(self._wake)
        except RuntimeError:  # the event loop has closed
            pass

    def _wake(self) -> None:
        ev, self._event = self._event, asyncio.Event()
        ev.set()

    async def next_cycle(self, seen_seq: int, timeout_s: float = 1.0) -> None:
        """Until a cycle after ``seen_seq`` (at once if there is one already), or ``timeout_s``:
        a dead loop still gets reported."""
        if self.service.seq != seen_seq:
            return
        with contextlib.suppress(asyncio.TimeoutError):
            await asyncio.wait_for(self._event.wait(), timeout_s)

    @contextlib.contextmanager
    def client(self):
        """One stream client; 503 past ``serve.max_stream_clients``."""
        if self.clients >= self.max_clients:
            raise Refused(503, f"too many stream clients (serve.max_stream_clients {self.max_clients})")
        self.clients += 1
        try:
            yield
        finally:
            self.clients -= 1

    def status_text(self) -> tuple[int, bytes]:
        seq = self.service.seq
        if seq != self._text[0]:
            self._text = (seq, status_bytes(self.service.status()))
        return self._text

    def status_text_now(self) -> bytes:
        """The status as of now, cycle or not (its ``loop.alive`` tells a stalled loop)."""
        return status_bytes(self.service.status())

    async def jpeg(self) -> tuple[int, Optional[bytes]]:
        """The latest cycle's annotated frame, encoded once however many ask."""
        async with self._jpeg_lock:
            seq, view = self.service.view()
            if seq != self._jpeg[0]:
                self._jpeg = (seq, await self._aio.run_in_executor(None, encode_view, view))
            return self._jpeg

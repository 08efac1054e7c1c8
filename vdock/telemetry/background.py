"""Telemetry off the control loop's thread: cycles are queued and a worker thread encodes,
writes and serves them, so recording a frame (copying, compressing, writing a megabyte)
never delays the next command."""

from __future__ import annotations

import queue
import sys
import threading
from typing import Optional

from vdock.errors import InputError
from vdock.telemetry.cycle import Cycle, Sink

_STOP = object()


class Background:
    """Runs ``sink`` on a worker thread. ``drop_when_full``: the real-time loop never waits, and
    cycles the worker has no room for are dropped and counted (warned about on close);
    otherwise (the simulation, a video file) the producer waits, so nothing is lost."""

    def __init__(self, sink: Sink, drop_when_full: bool = False, max_queued: int = 64):
        self.sink, self.drop_when_full = sink, drop_when_full
        self.dropped = 0
        self._q: queue.Queue = queue.Queue(maxsize=max_queued)
        self._error: BaseException | None = None
        self._stop_sent = False
        self._thread = threading.Thread(target=self._work, name="vdock-telemetry", daemon=True)
        self._thread.start()

    def _work(self) -> None:
        while True:
            c = self._q.get()
            if c is _STOP:
                return
            if self._error is None:
                try:
                    self.sink.cycle(c)
                except BaseException as exc:  # reported on close, in the caller's thread
                    self._error = exc

    def _stop(self) -> None:
        """Let the worker write what is queued, then end it."""
        while self._thread.is_alive():
            if not self._stop_sent:
                try:
                    self._q.put(_STOP, timeout=0.1)
                except queue.Full:
                    continue
                self._stop_sent = True
            self._thread.join(0.1)

    def cycle(self, c: Cycle) -> None:
        if self.drop_when_full:
            try:
                self._q.put_nowait(c)
            except queue.Full:
                self.dropped += 1
        else:
            self._q.put(c)

    def close(self, complete: Optional[bool] = None) -> None:
        try:
            self._stop()
        finally:  # also after a Ctrl-C while the last cycles were written: the worker is done first
            self._stop()
            self.sink.close(complete)  # (during an exception: the sink keeps what it has, see McapRecorder.close)
        if self.dropped:
            sys.stderr.write(f"vdock: telemetry fell behind: {self.dropped} cycles were not recorded or served\n")
        if isinstance(self._error, OSError):  # a full disk, a vanished folder: one line, exit 2
            raise InputError(f"telemetry stopped: {self._error.strerror or self._error}") from None
        if self._error is not None:
            raise self._error

"""A Foxglove WebSocket server (``foxglove.websocket.v1``, and ``foxglove.sdk.v1``, the same
protocol under the name the newest Foxglove tools send): serverInfo, advertise, subscribe,
unsubscribe and binary message data, enough for Foxglove and Lichtblick to watch live.

The server runs in its own thread with its own asyncio loop. ``publish`` never blocks the
caller: a message goes to each subscribed client's queue, and a slow client loses its
oldest queued messages rather than slowing the robot down.
"""

from __future__ import annotations

import asyncio
import base64
import collections
import json
import struct
import threading
import time
from dataclasses import dataclass, field

from websockets.asyncio.server import ServerConnection, serve
from websockets.exceptions import ConnectionClosed

SUBPROTOCOLS = ("foxglove.websocket.v1", "foxglove.sdk.v1")
_BINARY = {"protobuf", "flatbuffer"}  # schema encodings that the protocol sends base64-encoded
QUEUE_PER_CLIENT = 32  # messages; past this a client's oldest are dropped


@dataclass(eq=False)
class _Client:
    ws: ServerConnection
    queue: collections.deque = field(default_factory=lambda: collections.deque(maxlen=QUEUE_PER_CLIENT))
    ready: asyncio.Event = field(default_factory=asyncio.Event)
    subs: dict = field(default_factory=dict)  # subscription id -> channel id
    dropped: int = 0


class FoxgloveWsServer:
    """Serve channels to Foxglove clients; raises ``OSError`` when the address cannot be bound."""

    def __init__(self, host: str, port: int, name: str = "vdock"):
        self.name = name
        self.session = str(time.time_ns())
        self._channels: dict[int, dict] = {}  # channel id -> advertisement
        self._subscribed: dict[int, dict] = {}  # channel id -> {client: subscription id}; the loop's thread writes
        self._clients: set[_Client] = set()
        self._loop = asyncio.new_event_loop()
        self._started = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, args=(host, port), name="vdock-live", daemon=True)
        self._thread.start()
        self._started.wait()
        if self._error is not None:
            raise self._error

    # ------------------------------------------------------------------ caller's side
    def add_channel(self, cid: int, topic: str, encoding: str, schema_name: str, schema_encoding: str,
                    schema: bytes) -> None:
        text = base64.b64encode(schema).decode() if schema_encoding in _BINARY else schema.decode()
        ad = {"id": cid, "topic": topic, "encoding": encoding, "schemaName": schema_name, "schema": text,
              "schemaEncoding": schema_encoding}
        self._loop.call_soon_threadsafe(self._advertise, ad)

    def has_subscribers(self, cid: int) -> bool:
        return bool(self._subscribed.get(cid))

    def publish(self, cid: int, log_time_ns: int, data: bytes) -> None:
        if self.has_subscribers(cid):
            self._loop.call_soon_threadsafe(self._deliver, cid, log_time_ns, data)

    def close(self) -> None:
        if self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._stop.set)
            self._thread.join(timeout=5)

    # ------------------------------------------------------------------ the server's thread
    def _run(self, host: str, port: int) -> None:
        asyncio.set_event_loop(self._loop)
        try:
            self._loop.run_until_complete(self._main(host, port))
        except BaseException as exc:  # bind failures reach the caller
            if not self._started.is_set():
                self._error = exc
        finally:
            self._started.set()
            self._loop.close()

    async def _main(self, host: str, port: int) -> None:
        self._stop = asyncio.Event()
        async with serve(self._handle, host, port, subprotocols=list(SUBPROTOCOLS), compression=None,
                         max_size=2 ** 20, write_limit=2 ** 22) as server:
            self.port = server.sockets[0].getsockname()[1]
            self._started.set()
            await self._stop.wait()
            for c in list(self._clients):
                await c.ws.close()

    def _advertise(self, ad: dict) -> None:
        self._channels[ad["id"]] = ad
        text = json.dumps({"op": "advertise", "channels": [ad]})
        for c in self._clients:
            asyncio.ensure_future(self._send_text(c, text))

    def _deliver(self, cid: int, log_time_ns: int, data: bytes) -> None:
        for client, sub in list(self._subscribed.get(cid, {}).items()):
            if len(client.queue) == client.queue.maxlen:
                client.dropped += 1
            client.queue.append(b"\x01" + struct.pack("<IQ", sub, log_time_ns) + data)
            client.ready.set()

    async def _send_text(self, c: _Client, text: str) -> None:
        try:
            await c.ws.send(text)
        except ConnectionClosed:
            pass

    async def _sender(self, c: _Client) -> None:
        try:
            while True:
                await c.ready.wait()
                c.ready.clear()
                while c.queue:
                    await c.ws.send(c.queue.popleft())
        except ConnectionClosed:
            pass

    async def _handle(self, ws: ServerConnection) -> None:
        if ws.subprotocol not in SUBPROTOCOLS:
            await ws.close(1002, f"subprotocol must be one of {', '.join(SUBPROTOCOLS)}")
            return
        c = _Client(ws)
        await ws.send(json.dumps({"op": "serverInfo", "name": self.name, "capabilities": [],
                                  "supportedEncodings": [], "metadata": {}, "sessionId": self.session}))
        if self._channels:
            await ws.send(json.dumps({"op": "advertise", "channels": list(self._channels.values())}))
        self._clients.add(c)
        sender = asyncio.ensure_future(self._sender(c))
        try:
            async for msg in ws:
                if isinstance(msg, str):
                    self._control(c, msg)
        except ConnectionClosed:
            pass
        finally:
            sender.cancel()
            self._clients.discard(c)
            for subs in self._subscribed.values():
                subs.pop(c, None)

    def _control(self, c: _Client, text: str) -> None:
        try:
            op = json.loads(text)
        except ValueError:
            return
        if op.get("op") == "subscribe":
            for s in op.get("subscriptions", []):
                cid, sub = s.get("channelId"), s.get("id")
                if cid in self._channels and isinstance(sub, int):
                    c.subs[sub] = cid
                    self._subscribed.setdefault(cid, {})[c] = sub
        elif op.get("op") == "unsubscribe":
            for sub in op.get("subscriptionIds", []):
                cid = c.subs.pop(sub, None)
                if cid is not None:
                    self._subscribed.get(cid, {}).pop(c, None)

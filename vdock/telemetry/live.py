"""The live view: the same channels served over the Foxglove WebSocket protocol
(``foxglove.websocket.v1``, ``ws_server``), for Foxglove's "Open connection"."""

from __future__ import annotations

import ipaddress
import sys
import time
from typing import Optional

from vdock.errors import InputError
from vdock.telemetry.cycle import Cycle
from vdock.telemetry.messages import ChannelSpec, Encoder
from vdock.telemetry.ws_server import FoxgloveWsServer

DEFAULT_HOST, DEFAULT_PORT = "127.0.0.1", 8765


def parse_address(text: str) -> tuple[str, int]:
    """``[HOST:]PORT`` (``[::1]:PORT`` for IPv6); the host defaults to loopback."""
    host, sep, port = text.rpartition(":")
    host = host.strip("[]") if sep else DEFAULT_HOST
    try:
        num = int(port)
    except ValueError:
        num = -1
    if not 0 <= num <= 65535 or (sep and not host):
        raise InputError(f"--live {text}: expected [HOST:]PORT, e.g. 8765 or 127.0.0.1:8765")
    return host, num


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class LiveServer:
    """A sink serving each cycle to connected Foxglove clients. ``pace`` (a real-time factor)
    makes an unclocked producer (the simulation, a video file) wait for the wall clock, so a
    person can watch; the real-time loop needs none."""

    def __init__(self, address: str, encoder: Encoder, pace: Optional[float] = None):
        host, port = parse_address(address)
        self.encoder, self.pace = encoder, pace
        try:
            self.server = FoxgloveWsServer(host, port)
        except OSError as exc:
            why = exc.strerror or str(exc)
            if "in use" in why.lower():
                why = "address already in use"
            raise InputError(f"--live {host}:{port}: {why}") from None
        self.host, self.port = host, self.server.port
        if not is_loopback(host):
            sys.stderr.write(f"vdock: warning: --live on {host}: anyone who can reach this address can watch "
                             "the camera and the robot's state (no authentication)\n")
        shown = f"[{host}]" if ":" in host else host
        sys.stderr.write(f"vdock: live at ws://{shown}:{self.port} (Foxglove: Open connection, Foxglove WebSocket)\n")
        sys.stderr.flush()
        self._channels: dict[str, int] = {}  # topic -> channel id
        self._wall0: Optional[float] = None

    def _channel(self, spec: ChannelSpec) -> int:
        cid = self._channels.get(spec.topic)
        if cid is None:
            cid = self._channels[spec.topic] = len(self._channels) + 1
            self.server.add_channel(cid, spec.topic, spec.message_encoding, spec.schema_name, spec.schema_encoding,
                                    spec.schema_data)
        return cid

    def _wait(self, t_s: float) -> None:
        now = time.monotonic()
        if self._wall0 is None:
            self._wall0 = now - t_s / self.pace
        delay = self._wall0 + t_s / self.pace - now
        if delay > 0:
            time.sleep(delay)

    def cycle(self, c: Cycle) -> None:
        if self.pace:
            self._wait(c.t_s)
        if self._channels and not any(self.server.has_subscribers(i) for i in self._channels.values()):
            return  # nobody is watching: skip the encoding
        t = self.encoder.log_time_ns(c)
        for spec, data in self.encoder.messages(c):
            self.server.publish(self._channel(spec), t, data)

    def close(self, complete: Optional[bool] = None) -> None:
        self.server.close()

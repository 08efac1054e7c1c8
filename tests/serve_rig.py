"""A served simulated robot for the `vdock serve` tests: the service, its server on a free
loopback port, and a small real HTTP client."""

from __future__ import annotations

import json
import time
import urllib.error
import urllib.request
from typing import Optional

from vdock.config import Config
from vdock.runtime import ScaledClock
from vdock.serve.app import ServerThread, make_app
from vdock.serve.service import DockingService
from vdock.sim.scenario import Scenario
from vdock.sim.world import SimBaseDevice, SimCamera, SimServoDevice, World


class Served:
    """World + sim devices + DockingService + server; ``speed``: sim time per real second."""

    def __init__(self, cfg: Optional[Config] = None, start=(0.0, -200.0, 90.0), speed: float = 4.0,
                 token: Optional[str] = None):
        self.cfg = cfg or Config()
        self.world = World(self.cfg, Scenario("t", start))
        self.camera, self.base = SimCamera(self.world), SimBaseDevice(self.world)
        self.servo = SimServoDevice(self.world)
        self.service = DockingService(self.cfg, self.camera, self.servo, self.base, ScaledClock(speed),
                                      self.world.advance)
        self.server = ServerThread(make_app(self.service, token), "127.0.0.1", 0)
        self.port = self.server.start()
        self.url = f"http://127.0.0.1:{self.port}"
        self.service.start()
        self.wait_for(lambda st: st["state"] == "Idle" and st["loop"]["alive"], 30.0)

    def call(self, method: str, path: str, body: Optional[bytes | dict] = None, headers: Optional[dict] = None,
             raw: bool = False):
        """(status, JSON answer or raw bytes, headers)."""
        data = json.dumps(body).encode() if isinstance(body, dict) else body
        req = urllib.request.Request(self.url + path, data=data, method=method, headers=headers or {})
        try:
            with urllib.request.urlopen(req, timeout=10) as r:
                status, payload, hdrs = r.status, r.read(), r.headers
        except urllib.error.HTTPError as e:
            status, payload, hdrs = e.code, e.read(), e.headers
        if raw:
            return status, payload, hdrs
        return status, (json.loads(payload) if payload else None), hdrs

    def wait_for(self, pred, timeout_s: float) -> dict:
        """Poll the service (not over HTTP: that would count as a client's poll) until ``pred(status)``."""
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            st = self.service.status()
            if st.get("loop") and pred(st):
                return st
            time.sleep(0.01)
        raise AssertionError(f"timed out; last status: state {st['state']}, fault {st.get('fault')}, "
                             f"result {st.get('result')}")

    def close(self) -> None:
        self.server.stop()
        self.service.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

"""The docking service: the devices and an idle :class:`RuntimeLoop` on its own thread.

The loop is the one of ``vdock run``, with its watchdogs and stop-first fault
handling; here it starts with the base at zero and takes its dockings and
undockings from clients.  This module decides, atomically, whether a request
may go ahead (409 while busy or when not docked, 503 while a device is faulted
or the loop is not running) and keeps the latest cycle's status for the API.
A stop is never refused.  With ``serve.deadman_s`` a docking stops when no
client has polled for that long.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import threading
import time
from typing import Callable, Optional

from vdock.config import Config
from vdock.drivers.interfaces import Base, CameraSource, PanServo
from vdock.features import Features
from vdock.runtime import RuntimeLoop

_FEATURES = ("B_f", "u_L", "u_B", "u_R", "dl")
_LATENCY_EVERY = 10  # cycles between latency summaries


class Refused(Exception):
    """A request the service will not carry out: HTTP ``status`` and why."""

    def __init__(self, status: int, message: str):
        self.status = status
        super().__init__(message)


class DockingService:
    """Owns camera, servo and base (and closes them); runs the loop on a thread."""

    def __init__(self, cfg: Config, camera: CameraSource, servo: PanServo, base: Base, clock=None,
                 tick: Optional[Callable[[float], None]] = None, odometry_contact: bool = False,
                 extra_closers: tuple = ()):
        self.cfg = cfg
        self._closers = (camera, servo, base, *extra_closers)
        self.odometry_contact = odometry_contact
        self.loop = RuntimeLoop(cfg, camera, servo, base, clock, None, tick, odometry_contact=odometry_contact,
                                idle=True, on_cycle=self._on_cycle)
        self._lock = threading.Lock()  # the snapshot
        self._request_lock = threading.Lock()  # one decision on a request at a time
        self._status: dict = {}
        self._view: tuple = (None, None, None, ())
        self.seq = 0
        self._last_cycle = 0.0  # monotonic time of the last cycle
        self._latency = {"latency_p50_ms": None, "latency_p99_ms": None}
        self._docked_by_odometry = False
        self._result_seen = None
        self._timeline: list = []
        self._timeline_of: tuple = (None, 0)  # (the loop's states list, its length) when copied
        self.last_poll = time.monotonic()
        self.listeners: list[Callable[[], None]] = []  # called from the loop thread after each cycle
        self.thread: Optional[threading.Thread] = None
        self.crash = ""

    # ------------------------------------------------------------------ lifetime
    def start(self) -> None:
        self.thread = threading.Thread(target=self._run, name="vdock-loop", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        try:
            self.loop.run(math.inf)  # stops the base itself on the way out
        except Exception as exc:  # a bug must neither leave the base moving nor the API claiming health
            self.crash = f"{type(exc).__name__}: {exc}"
            self.loop.request("stop", "the loop stopped")
            print(f"vdock serve: the loop stopped: {self.crash}", file=sys.stderr)

    def close(self) -> None:
        """Stop the base, end the loop, close the devices."""
        self.loop.request("stop", "service closing")
        self.loop.stop_event.set()
        if self.thread is not None:
            self.thread.join(timeout=5.0)
        for d in self._closers:
            d.close()

    # ------------------------------------------------------------------ the loop's side
    def _on_cycle(self, row: dict, frame, det) -> None:
        loop, now = self.loop, time.monotonic()
        res = loop.result
        if res is not None and res is not self._result_seen:
            self._result_seen = res
            if self.odometry_contact and res.outcome in ("docked", "undocked"):
                self._docked_by_odometry = res.outcome == "docked"
        if loop.sup is not None and self.cfg.serve.deadman_s and now - self.last_poll > self.cfg.serve.deadman_s:
            loop.request("stop", f"deadman: no client polled for {self.cfg.serve.deadman_s:g} s")
        status = self._status_of(row)
        lines = (f"{row['state']}  t={row['t_s']:.1f} s",) + ((f"FAULT {row['fault']}",) if row["fault"] else ())
        shown = Features(bool(row["B_f"]), row["u_L"], row["u_B"], row["u_R"], row["dl"]) if "B_f" in row else None
        with self._lock:
            self._status, self.seq, self._last_cycle = status, self.seq + 1, now
            self._view = (frame.image if frame is not None else None, det, shown, lines)
        for notify in self.listeners:
            notify()

    def _status_of(self, row: dict) -> dict:
        """What GET /api/status says about this cycle (the loop's health is added when asked)."""
        loop = self.loop
        rep, res, sup, sent = loop.report, loop.result, loop.sup, loop.sent
        if self._timeline_of[0] is not rep.states or self._timeline_of[1] != len(rep.states):  # new mission/state
            self._timeline_of = (rep.states, len(rep.states))
            self._timeline = [{"state": s, "t_s": t} for s, t in rep.states]
        if self.seq % _LATENCY_EVERY == 0 and rep.latency_ms:
            lat = sorted(list(rep.latency_ms)[-300:])
            self._latency = {"latency_p50_ms": round(lat[len(lat) // 2], 3),
                             "latency_p99_ms": round(lat[min(len(lat) - 1, int(0.99 * len(lat)))], 3)}
        faults = list(rep.faults)
        feats = {k: row.get(k) for k in _FEATURES}
        feats["B_f"] = None if feats["B_f"] is None else bool(feats["B_f"])
        return {
            "seq": self.seq + 1, "t_s": row["t_s"], "state": row["state"], "active": sup is not None,
            "mission": loop.mission if sup is not None else None, "docked": self._docked(row),
            "fault": row["fault"] or None,
            "last_fault": {"t_s": faults[-1][0], "cause": faults[-1][1]} if faults else None,
            "result": dataclasses.asdict(res) if res is not None else None,
            "features": feats, "l_set_px": self.cfg.decision.l_set_px, "u0_px": self.cfg.camera.u0_px,
            "servo_deg": row["servo_deg"],
            # what the base was sent: zero where a stop landed mid-cycle or a device failed
            "command": {"v_cm_s": sent[0] if sent else row.get("v_cmd_cm_s"),
                        "w_rad_s": sent[1] if sent else row.get("w_cmd_rad_s"), "servo_deg": row.get("servo_cmd_deg")},
            "feedback": {"v_cm_s": row["fb_v_cm_s"], "w_rad_s": row["fb_w_rad_s"], "contact": bool(row["contact"])},
            "timeline": self._timeline,
            "events": [{"t_s": round(t, 2), "text": e} for t, e in (sup.events[-10:] if sup is not None else [])],
            "loop": {"rate_hz": self.cfg.runtime.rate_hz, "cycles": self.seq + 1,
                     "deadline_misses": rep.deadline_misses, **self._latency},
        }

    def _docked(self, row: dict) -> bool:
        return self._docked_by_odometry if self.odometry_contact else bool(row["contact"])

    # ------------------------------------------------------------------ the clients' side
    def status(self) -> dict:
        """The latest cycle's status, with the loop's health as of now."""
        with self._lock:
            st, last = dict(self._status), self._last_cycle
        age = time.monotonic() - last if last else None
        alive = self.alive_at(age)
        # a mission just asked for counts before the loop's next cycle; one just ended, once reported
        st["active"] = bool(st.get("active")) or self.loop.busy()
        st["loop"] = {**st.get("loop", {}), "alive": alive,
                      "last_cycle_age_ms": None if age is None else round(1e3 * age, 1), "crash": self.crash or None}
        if not st.get("state"):
            st.update({"state": "Starting", "docked": False, "fault": None})
        return st

    def alive_at(self, age_s: Optional[float]) -> bool:
        """The loop is running: its last cycle is recent (10 periods, at least 1 s)."""
        limit = max(1.0, 10.0 / self.cfg.runtime.rate_hz)
        return not self.crash and age_s is not None and age_s < limit

    def view(self) -> tuple[int, tuple]:
        """(seq, (image or None, detection, features, text lines)) of the latest cycle."""
        with self._lock:
            return self.seq, self._view

    def touch(self) -> None:
        """A client polled: keeps the deadman from stopping a docking."""
        self.last_poll = time.monotonic()

    def _check_healthy(self) -> dict:
        st = self.status()
        if not st["loop"]["alive"]:
            raise Refused(503, f"the loop is not running{': ' + self.crash if self.crash else ''}")
        if st["fault"]:
            raise Refused(503, f"device fault: {st['fault']}")
        return st

    def dock(self, client: str = "api") -> None:
        with self._request_lock:
            st = self._check_healthy()
            if self.loop.busy():
                raise Refused(409, f"busy: {self.loop.mission or 'a mission'} in progress ({st['state']})")
            if st["docked"]:
                raise Refused(409, "already docked")
            self.touch()
            self.loop.request("dock", client)

    def undock(self, client: str = "api") -> None:
        with self._request_lock:
            st = self._check_healthy()
            if self.loop.busy():
                raise Refused(409, f"busy: {self.loop.mission or 'a mission'} in progress ({st['state']})")
            if not st["docked"]:
                raise Refused(409, "not docked")
            self.touch()
            self.loop.request("undock", client)

    def cancel(self, client: str = "api") -> None:
        with self._request_lock:
            if not self.loop.busy():
                raise Refused(409, "nothing to cancel: no docking or undocking in progress")
            self.loop.request("cancel", f"cancelled by {client}")

    def stop(self, client: str = "api") -> None:
        """Base to zero now, whatever the state; ends any mission."""
        self.loop.request("stop", f"stopped by {client}")
        with self._lock:  # what the base was last told, until the next cycle reports
            if "command" in self._status:
                self._status = {**self._status, "command": {**self._status["command"], "v_cm_s": 0.0, "w_rad_s": 0.0}}


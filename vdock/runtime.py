"""The real-time loop of ``vdock run``: newest frame -> detector -> tracker ->
supervisor (state machine) -> servo and base, at a fixed rate.

Only this loop reads a clock.  Watchdogs: no fresh frame, a servo error or
timeout, base feedback silent or reporting an e-stop or a fault: the base is
commanded to zero at once, the servo holds, the cause is logged and reported,
and the loop resumes when healthy (``runtime.on_fault: wait``) or exits.
Every cycle is logged (flushed), with its latency and deadline misses.
"""

from __future__ import annotations

import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional

from vdock.config import Config
from vdock.control.supervisor import DockingSupervisor, Failure
from vdock.drivers.interfaces import Base, CameraSource, DeviceError, PanServo
from vdock.features import Features
from vdock.runlog import CsvLog
from vdock.vision.pipeline import VisionPipeline
from vdock.vision.tracker import camera_rate

RUN_FIELDS = ("t_s", "state", "fault", "frame_seq", "frame_age_ms", "servo_deg", "B_f", "u_L", "u_B", "u_R", "dl",
              "v_cmd_cm_s", "w_cmd_rad_s", "servo_cmd_deg", "fb_v_cm_s", "fb_w_rad_s", "contact", "latency_ms",
              "deadline_miss")


class RealClock:
    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        d = t - time.monotonic()
        if d > 0:
            time.sleep(d)


class SteppedClock:
    """Virtual time that jumps to each deadline: runs a simulated robot as fast as it can."""

    def __init__(self):
        self.t = 0.0

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        self.t = max(self.t, t)


@dataclass
class RunReport:
    docked: bool = False
    reason: Optional[str] = None
    detail: str = ""
    cycles: int = 0
    faults: list = field(default_factory=list)  # (t_s, cause)
    latency_ms: list = field(default_factory=list)
    period_ms: list = field(default_factory=list)
    deadline_misses: int = 0
    interrupted: bool = False
    states: list = field(default_factory=list)

    @property
    def exit_code(self) -> int:
        if self.docked:
            return 0
        if self.interrupted:
            return 130
        return Failure(self.reason).exit_code if self.reason else 1


class RuntimeLoop:
    def __init__(self, cfg: Config, camera: CameraSource, servo: PanServo, base: Base, clock=None,
                 log_path: Optional[str | Path] = None, tick: Optional[Callable[[float], None]] = None,
                 odometry_contact: bool = False, recorder=None):
        self.cfg = cfg
        self.camera, self.servo, self.base = camera, servo, base
        self.clock = clock or RealClock()
        if hasattr(camera, "clock") and camera.clock is None:
            camera.clock = self.clock
        self.tick = tick  # the simulated world's physics step, after each cycle
        self.pipeline = VisionPipeline(cfg)
        self.sup = DockingSupervisor(cfg)
        self.log = CsvLog(log_path, RUN_FIELDS) if log_path else None
        self.stop_event = threading.Event()
        self.report = RunReport()
        self.odometry_contact = odometry_contact
        self._parking_cm = 0.0
        self.recorder = recorder
        self._reset_next = False
        self._old_handlers: dict = {}

    # ------------------------------------------------------------------ health
    def _health(self, frame, last_seq: int, last_fresh: float, fb, last_fb_seq: int, last_fb: float,
                now: float) -> str:
        rt = self.cfg.runtime
        if getattr(self.camera, "ended", False) and (frame is None or frame.seq == last_seq):
            return "camera: stream ended"
        if frame is None or now - last_fresh > rt.frame_timeout_s:
            return f"camera: no fresh frame for {1e3 * (now - last_fresh):.0f} ms"
        if getattr(self.camera, "frozen_count", 0) >= max(2, int(rt.frame_timeout_s * self.cfg.camera.fps)):
            return "camera: frozen (identical frames)"
        if fb is None:
            return "base: no feedback"
        if fb.estop:
            return "base: e-stop"
        if fb.fault:
            return f"base: fault {fb.fault}"
        if now - last_fb > rt.feedback_timeout_s:
            return f"base: feedback silent for {1e3 * (now - last_fb):.0f} ms"
        return ""

    def _safe_stop(self) -> None:
        try:
            self.base.stop()
        except DeviceError as exc:
            self.report.faults.append((self.clock.now(), f"stop failed: {exc}"))
        try:
            self.servo.hold()
        except DeviceError:
            pass

    # ------------------------------------------------------------------ loop
    def run(self, max_time_s: float = 600.0) -> RunReport:
        rt, rep = self.cfg.runtime, self.report
        period = 1.0 / rt.rate_hz
        t0 = self.clock.now()
        # staleness is judged in real time: the devices live in it, whatever the loop's clock
        w0 = time.monotonic()
        last_seq, last_fresh = -1, w0
        last_fb_seq, last_fb = -1, w0
        fault, fault_since, healthy_since = "", 0.0, None
        servo_prev: Optional[float] = None
        prev_now = t0
        k = 0
        try:
            while not self.stop_event.is_set():
                now = self.clock.now()
                if k:
                    rep.period_ms.append(1e3 * (now - prev_now))
                prev_now = now
                if now - t0 > max_time_s:
                    rep.reason, rep.detail = Failure.TIMEOUT.value, f"run longer than {max_time_s:.0f} s"
                    break
                frame = self.camera.latest()
                wall0 = time.perf_counter()  # latency: frame in -> command out
                real = time.monotonic()
                if frame is not None and frame.seq != last_seq:
                    last_seq, last_fresh = frame.seq, real
                servo_deg, fb, cause = None, None, ""
                try:
                    servo_deg = self.servo.read_angle_deg()
                except DeviceError as exc:
                    cause = str(exc)
                try:
                    fb = self.base.feedback()
                    if fb.seq != last_fb_seq:
                        last_fb_seq, last_fb = fb.seq, real
                except DeviceError as exc:
                    cause = cause or str(exc)
                cause = cause or self._health(frame, last_seq, last_fresh, fb, last_fb_seq, last_fb, real)
                row = {"t_s": round(now - t0, 4), "frame_seq": frame.seq if frame else "",
                       "frame_age_ms": round(1e3 * (now - frame.stamp_s), 2) if frame else "",
                       "servo_deg": servo_deg, "fb_v_cm_s": fb.v_cm_s if fb else None,
                       "fb_w_rad_s": fb.w_rad_s if fb else None, "contact": int(bool(fb and fb.contact))}
                if cause:
                    if not fault:
                        self._safe_stop()  # stop first, then report
                        fault, fault_since = cause, now
                        rep.faults.append((round(now - t0, 3), cause))
                    else:
                        try:
                            self.base.stop()  # keep it stopped while the fault lasts
                        except DeviceError:
                            pass
                    healthy_since = None
                    row.update({"state": self.sup.label, "fault": cause, "v_cmd_cm_s": 0.0, "w_cmd_rad_s": 0.0})
                    self._write(row)
                    if rt.on_fault == "exit" or now - fault_since > rt.fault_exit_s:
                        self.sup.fault(cause)
                        rep.reason, rep.detail = Failure.DRIVER_FAULT.value, cause
                        break
                else:
                    if fault:
                        healthy_since = healthy_since if healthy_since is not None else now
                        if now - healthy_since < rt.resume_after_s:
                            self._safe_stop()
                            row.update({"state": self.sup.label, "fault": f"recovering from {fault}"})
                            self._write(row)
                            self._next(k, t0, period)
                            k += 1
                            continue
                        fault = ""
                        self.pipeline.tracker.reset()
                        self._reset_next = True
                    prev = servo_prev if servo_prev is not None else servo_deg
                    rate = camera_rate(fb.w_rad_s, servo_deg, prev, period)
                    servo_prev = servo_deg
                    feats, det = self.pipeline.process(frame.image, period, rate)
                    contact = bool(fb.contact)
                    if self.odometry_contact and self.sup.dm.state.label == "Parking":
                        self._parking_cm += max(0.0, fb.v_cm_s) * period
                        contact = contact or self._parking_cm >= self.cfg.decision.r_g_cm
                    cmd = self.sup.step(feats, servo_deg, period, contact)
                    try:
                        self.servo.set_angle_deg(cmd.servo_deg)
                        self.base.send(cmd.v_cm_s, cmd.w_rad_s)
                    except DeviceError as exc:
                        self._safe_stop()
                        fault, fault_since = str(exc), now
                        rep.faults.append((round(now - t0, 3), str(exc)))
                    lat = 1e3 * (time.perf_counter() - wall0)
                    miss = lat > 1e3 * period
                    rep.latency_ms.append(lat)
                    rep.deadline_misses += int(miss)
                    row.update(self._feature_cols(feats))
                    row.update({"state": self.sup.label, "fault": "", "v_cmd_cm_s": cmd.v_cm_s,
                                "w_cmd_rad_s": cmd.w_rad_s, "servo_cmd_deg": cmd.servo_deg,
                                "latency_ms": round(lat, 3), "deadline_miss": int(miss)})
                    if self.recorder is not None:
                        self.recorder.add(frame.image, now - t0, period, servo_deg, rate, contact, self.sup.label,
                                          feats, cmd.v_cm_s, cmd.w_rad_s, cmd.servo_deg, self._reset_next)
                        self._reset_next = False
                    if not rep.states or rep.states[-1][0] != self.sup.label:
                        rep.states.append((self.sup.label, round(now - t0, 3)))
                    self._write(row)
                    if self.sup.done:
                        out = self.sup.outcome
                        rep.docked = out.docked
                        rep.reason = out.reason.value if out.reason else None
                        rep.detail = out.detail
                        break
                self._next(k, t0, period)
                k += 1
            else:
                rep.interrupted = True
        finally:
            self._safe_stop()
            self._restore_signal_handlers()
            rep.cycles = k
            if self.log:
                self.log.close()
            if self.recorder is not None:
                self.recorder.close()
        return rep

    def _next(self, k: int, t0: float, period: float) -> None:
        if self.tick is not None:
            self.tick(period)
        self.clock.sleep_until(t0 + (k + 1) * period)

    @staticmethod
    def _feature_cols(f: Features) -> dict:
        r = lambda x: None if x is None else round(float(x), 3)  # noqa: E731
        return {"B_f": int(f.B_f), "u_L": r(f.u_L), "u_B": r(f.u_B), "u_R": r(f.u_R), "dl": r(f.dl)}

    def _write(self, row: dict) -> None:
        if self.log:
            self.log.write(row)

    def install_signal_handlers(self) -> None:
        """SIGINT and SIGTERM stop the base before the process exits; the previous handlers come
        back when :meth:`run` ends (a process that goes on, or forks workers, must not keep them)."""
        def handler(signum, frame):
            self.stop_event.set()
            self._safe_stop()
        self._old_handlers = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}

    def _restore_signal_handlers(self) -> None:
        for s, h in self._old_handlers.items():
            signal.signal(s, h)
        self._old_handlers = {}

"""The real-time loop of ``vdock run``: newest frame -> detector -> tracker ->
supervisor (state machine) -> servo and base, at a fixed rate.

Only this loop reads a clock.  Watchdogs: no fresh frame, a servo error or
timeout, base feedback silent or reporting an e-stop or a fault (a named one:
"RC has priority", "standby", a fault bit): the base is commanded to zero at
once, the servo holds, the cause is logged and reported, and the loop resumes
when healthy (``runtime.on_fault: wait``) or exits.  A base *warning* (low
battery, RC link lost) is logged and reported and docking goes on.  Every
cycle is logged (flushed), with its latency and deadline misses.

``vdock run`` docks once and returns.  An *idle* loop (``vdock serve``) starts
with the base at zero, outlives each docking and takes its missions from
:meth:`RuntimeLoop.request`, called from any thread; a stop asked that way
zeroes the base in the caller's thread, and no later command of the cycle in
flight can undo it.
"""

from __future__ import annotations

import gc
import signal
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional

from vdock.config import Config
from vdock.control.decision import Command
from vdock.control.supervisor import DockingSupervisor, Failure
from vdock.drivers.interfaces import Base, CameraSource, DeviceError, PanServo
from vdock.features import Features
from vdock.runlog import CsvLog
from vdock.telemetry.cycle import Cycle, decision_fields
from vdock.vision.pipeline import VisionPipeline
from vdock.vision.tracker import camera_rate

RUN_FIELDS = ("t_s", "state", "fault", "warning", "frame_seq", "frame_age_ms", "servo_deg", "B_f", "u_L", "u_B", "u_R", "dl",
              "v_cmd_cm_s", "w_cmd_rad_s", "servo_cmd_deg", "fb_v_cm_s", "fb_w_rad_s", "contact", "latency_ms",
              "deadline_miss")


def settle_heap() -> None:
    """Collect once and move what is alive (modules, compiled kernels, config) out of the
    collector's reach, before a real-time loop starts.

    The cyclic collector's oldest generation otherwise walks that whole startup heap now and
    then, with the interpreter held: 72 ms at once under `benchmarks/serve_clients.py`'s
    flood, two cycles' budget at 30 Hz.  What is allocated later is still collected."""
    gc.collect()
    gc.freeze()


def _feedback(fb) -> dict:
    """Base feedback as telemetry fields."""
    if fb is None:
        return {}
    return {"fb_v_cm_s": fb.v_cm_s, "fb_w_rad_s": fb.w_rad_s, "estop": fb.estop, "base_fault": fb.fault}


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


class ScaledClock:
    """Real time run ``speed`` times faster: a simulated robot docks quicker but still paced."""

    def __init__(self, speed: float):
        self.speed = speed
        self._t0 = time.monotonic()

    def now(self) -> float:
        return (time.monotonic() - self._t0) * self.speed

    def sleep_until(self, t: float) -> None:
        d = (t - self.now()) / self.speed
        if d > 0:
            time.sleep(d)


@dataclass
class MissionResult:
    """How an idle loop's docking or undocking ended."""

    mission: str  # dock | undock
    outcome: str  # docked | undocked | failed | cancelled | stopped
    reason: Optional[str] = None  # a Failure value when failed
    detail: str = ""
    t_s: float = 0.0


@dataclass
class RunReport:
    docked: bool = False
    reason: Optional[str] = None
    detail: str = ""
    cycles: int = 0
    faults: list = field(default_factory=list)  # (t_s, cause)
    warnings: list = field(default_factory=list)  # (t_s, warning) each time the base's warning changes to one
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
                 odometry_contact: bool = False, sink=None, idle: bool = False,
                 on_cycle: Optional[Callable[[dict, object, object], None]] = None):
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
        self.sink = sink  # vdock.telemetry: recording, live view
        self._reset_next = False
        self._old_handlers: dict = {}
        self.idle = idle  # no docking until asked, and the loop outlives each one
        self.sup: Optional[DockingSupervisor] = None if idle else self.sup
        self.mission: Optional[str] = None if idle else "dock"
        self.result: Optional[MissionResult] = None  # the last mission's, when idle
        self.on_cycle = on_cycle  # called with (row, frame, detection) after every cycle
        self._requests: list[tuple[str, str]] = []
        self._cmd_lock = threading.Lock()  # orders a request's stop against the cycle's command
        self.sent: Optional[tuple[float, float]] = None  # (v_cm_s, w_rad_s) this cycle sent the base
        if idle:  # bounded: a service runs for days
            self.report.latency_ms, self.report.period_ms = deque(maxlen=3000), deque(maxlen=3000)
            self.report.faults = deque(maxlen=100)

    @property
    def label(self) -> str:
        """The state now: the supervisor's, or how the last mission ended."""
        if self.sup is not None:
            return self.sup.label
        return self.result.outcome.capitalize() if self.result is not None else "Idle"

    # ------------------------------------------------------------------ missions (idle loop)
    def request(self, kind: str, detail: str = "") -> None:
        """From any thread: "dock" or "undock" starts a mission at the next cycle, "cancel" ends
        it there, "stop" ends it and zeroes the base now (the servo, on a bus of its own that
        only the loop's thread talks to, holds at the next cycle)."""
        with self._cmd_lock:
            self._requests.append((kind, detail))
            if kind == "stop":
                self._stop_base()

    def busy(self) -> bool:
        """A mission runs, or has been asked for and not ended by a later request."""
        with self._cmd_lock:
            busy = self.sup is not None
            for kind, _ in self._requests:
                busy = kind in ("dock", "undock")
            return busy

    def _take_requests(self, servo_deg: Optional[float], now: float) -> None:
        with self._cmd_lock:  # held throughout: busy() never sees a request taken but not yet applied
            for kind, detail in self._requests:
                if kind in ("dock", "undock"):
                    self.sup = DockingSupervisor(self.cfg, servo_deg or 0.0)
                    if kind == "undock":
                        self.sup.start_undock()
                    self.mission, self._parking_cm, self.report.states = kind, 0.0, []
                elif self.sup is not None:
                    self._end_mission(MissionResult(self.mission, "stopped" if kind == "stop" else "cancelled",
                                                    None, detail), now)
            self._requests = []

    def _end_mission(self, res: MissionResult, now: float) -> None:
        self._safe_stop()
        res.t_s = round(now, 3)
        self.result, self.sup = res, None

    def _outcome_result(self) -> MissionResult:
        out = self.sup.outcome
        kind = "docked" if out.docked else ("undocked" if out.undocked else "failed")
        return MissionResult(self.mission, kind, out.reason.value if out.reason else None, out.detail)

    def _send(self, v_cm_s: float, w_rad_s: float) -> None:
        """Send the command to the base, or zero when a stop or cancel was asked while this cycle
        ran; ``sent`` says what went.  (The cycle's row and telemetry keep the planned command,
        which a replay compares with its own plan.)"""
        with self._cmd_lock:
            if self.stop_event.is_set() or any(k in ("stop", "cancel") for k, _ in self._requests):
                v_cm_s = w_rad_s = 0.0  # an end was asked (or a signal came) while this cycle ran
            self.base.send(v_cm_s, w_rad_s)
            self.sent = (v_cm_s, w_rad_s)

    # ------------------------------------------------------------------ health
    def _health(self, frame, last_seq: int, last_fresh: float, fb, last_fb_seq: int, last_fb: float,
                now: float) -> str:
        rt = self.cfg.runtime
        if getattr(self.camera, "ended", False) and (frame is None or frame.seq == last_seq):
            return f"camera: {getattr(self.camera, 'error', '') or 'stream ended'}"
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

    def _stop_base(self) -> None:
        try:
            self.base.stop()
        except DeviceError as exc:
            self.report.faults.append((self.clock.now(), f"stop failed: {exc}"))

    def _safe_stop(self) -> None:
        self._stop_base()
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
        warning = ""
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
                self.sent = None  # what this cycle sends the base (None: nothing)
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
                if fb is not None and fb.warning != warning:
                    warning = fb.warning
                    if warning:
                        rep.warnings.append((round(now - t0, 3), f"base: {warning}"))
                if self.idle:
                    self._take_requests(servo_deg, now - t0)
                row = {"t_s": round(now - t0, 4), "warning": warning, "frame_seq": frame.seq if frame else "",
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
                    row.update({"state": self.label, "fault": cause, "v_cmd_cm_s": 0.0, "w_cmd_rad_s": 0.0})
                    self._write(row, frame)
                    self._fault_cycle(k, now - t0, period, cause, servo_deg, fb)
                    if self.sup is not None and (rt.on_fault == "exit" or now - fault_since > rt.fault_exit_s):
                        self.sup.fault(cause)
                        if self.idle:  # the mission fails, the loop waits for health and the next one
                            self._end_mission(self._outcome_result(), now - t0)
                        else:
                            rep.reason, rep.detail = Failure.DRIVER_FAULT.value, cause
                            break
                else:
                    if fault:
                        healthy_since = healthy_since if healthy_since is not None else now
                        if now - healthy_since < rt.resume_after_s:
                            self._safe_stop()
                            row.update({"state": self.label, "fault": f"recovering from {fault}"})
                            self._write(row, frame)
                            self._fault_cycle(k, now - t0, period, row["fault"], servo_deg, fb)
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
                    if self.sup is None:  # idle: the base at zero, the servo where it is
                        cmd = Command.stop(servo_deg)
                    else:
                        if self.odometry_contact and self.sup.dm.state.label == "Parking":
                            self._parking_cm += max(0.0, fb.v_cm_s) * period
                            contact = contact or self._parking_cm >= self.cfg.decision.r_g_cm
                        cmd = self.sup.step(feats, servo_deg, period, contact)
                    try:
                        if self.sup is not None:
                            self.servo.set_angle_deg(cmd.servo_deg)
                        self._send(cmd.v_cm_s, cmd.w_rad_s)
                    except DeviceError as exc:
                        self._safe_stop()
                        self.sent = (0.0, 0.0)
                        fault, fault_since = str(exc), now
                        rep.faults.append((round(now - t0, 3), str(exc)))
                    lat = 1e3 * (time.perf_counter() - wall0)
                    miss = lat > 1e3 * period
                    rep.latency_ms.append(lat)
                    rep.deadline_misses += int(miss)
                    row.update(self._feature_cols(feats))
                    row.update({"state": self.label, "fault": "", "v_cmd_cm_s": cmd.v_cm_s,
                                "w_cmd_rad_s": cmd.w_rad_s, "servo_cmd_deg": cmd.servo_deg,
                                "latency_ms": round(lat, 3), "deadline_miss": int(miss)})
                    if self.sink is not None:
                        self.sink.cycle(Cycle(k, now - t0, period, v_cmd_cm_s=cmd.v_cm_s, w_cmd_rad_s=cmd.w_rad_s,
                                              servo_cmd_deg=cmd.servo_deg, frame=frame.image, detection=det,
                                              features=feats, servo_deg=servo_deg, cam_rate_rad_s=rate,
                                              contact=contact, latency_ms=lat, deadline_miss=miss,
                                              reset=self._reset_next, **_feedback(fb),
                                              **decision_fields(self.sup, self.label)))
                        self._reset_next = False
                    if not rep.states or rep.states[-1][0] != self.label:
                        rep.states.append((self.label, round(now - t0, 3)))
                    if self.idle and self.sup is not None and self.sup.done:
                        self._end_mission(self._outcome_result(), now - t0)
                    self._write(row, frame, det)
                    if self.sup is not None and self.sup.done:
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
            if self.sink is not None:  # (a run a signal ended keeps an earlier recording: see McapRecorder)
                self.sink.close(False if rep.interrupted else None)
        return rep

    def _fault_cycle(self, k: int, t_s: float, period: float, cause: str, servo_deg, fb) -> None:
        """Telemetry of a cycle in which the base was held stopped."""
        if self.sink is not None:
            self.sink.cycle(Cycle(k, t_s, period, processed=False, fault=cause, servo_deg=servo_deg,
                                  contact=bool(fb and fb.contact), **_feedback(fb), **decision_fields(self.sup, self.label)))

    def _next(self, k: int, t0: float, period: float) -> None:
        if self.tick is not None:
            self.tick(period)
        self.clock.sleep_until(t0 + (k + 1) * period)

    @staticmethod
    def _feature_cols(f: Features) -> dict:
        r = lambda x: None if x is None else round(float(x), 3)  # noqa: E731
        return {"B_f": int(f.B_f), "u_L": r(f.u_L), "u_B": r(f.u_B), "u_R": r(f.u_R), "dl": r(f.dl)}

    def _write(self, row: dict, frame=None, det=None) -> None:
        if self.log:
            self.log.write(row)
        if self.on_cycle is not None:
            self.on_cycle(row, frame, det)

    def install_signal_handlers(self) -> None:
        """SIGINT and SIGTERM stop the base before the process exits; the previous handlers come
        back when :meth:`run` ends (a process that goes on, or forks workers, must not keep them).

        The stop goes out from a thread of its own (:meth:`_signal_stop`): the handler runs on the
        main thread between two of its bytecodes, perhaps while the loop holds a driver's lock in
        the middle of a CAN send, and stopping the base from there waited on that lock forever (the
        base stopped only by its own command timeout, the process only by kill -9).  The loop's
        own end stops the base and holds the servo again."""
        def handler(signum, frame):
            self.stop_event.set()
            threading.Thread(target=self._signal_stop, name="vdock-signal-stop", daemon=True).start()
        self._old_handlers = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}

    def _signal_stop(self) -> None:
        """The base's stop that a signal asks for, ordered against the cycle's command
        (:meth:`_send`, which sends zero once the signal is seen): no motion command follows it."""
        with self._cmd_lock:
            self._stop_base()

    def _restore_signal_handlers(self) -> None:
        for s, h in self._old_handlers.items():
            signal.signal(s, h)
        self._old_handlers = {}

"""Failure handling around Algorithm 1: timeouts, retries, the near-dock gate,
contact confirmation, typed failure reasons, undocking.

The paper's state machine (:class:`DecisionMaker`) stays as it is; the
supervisor watches it and steps in:

- a timeout per state and for the whole docking;
- on a retryable failure (a state timeout, a failed gate, no contact) it backs
  out to R_g (reversing, B kept centred; blind while B is above the view) and
  restarts from Aiming, up to ``max_retries`` times;
- the near-dock gate: before Parking it stands still for a few cycles,
  estimates the lateral offset and heading error from the averaged features
  and retries when either is beyond tolerance;
- docking is confirmed by the contact signal (park line in sim, a mapped CAN
  signal on hardware) within ``parking_timeout_s``;
- undocking backs out of the station to R_g;
- a B whose border line does not grow while Adistance drives toward it is not the marker
  (:mod:`vdock.control.approach_check`): its bearing is ignored for a while and the search
  goes on.  The bearing is the camera's (heading integrated from the commanded turn rate, plus
  the servo, plus B's place in the image), so the supervisor needs no odometry.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from vdock.config import Config
from vdock.control.approach_check import ApproachCheck
from vdock.control.decision import Command, DecisionMaker, State
from vdock.control.pose_estimate import EntrancePoseEstimator, PoseEstimate
from vdock.features import Features


class Failure(str, enum.Enum):
    """Why a docking failed; the value is what logs and summary.json say."""

    DOCK_NOT_FOUND = "dock_not_found"
    LOST = "lost_during_approach"
    TIMEOUT = "timeout"
    GATE_FAILED = "gate_failed"
    NO_CONTACT = "no_contact"
    DRIVER_FAULT = "driver_fault"

    @property
    def exit_code(self) -> int:
        return {"dock_not_found": 10, "lost_during_approach": 11, "timeout": 12, "gate_failed": 13,
                "no_contact": 14, "driver_fault": 15}[self.value]


class Mode(enum.Enum):
    RUN = "run"  # Algorithm 1 drives
    GATE = "Gate"
    BACKOUT = "Backout"
    REPOSITION = "Reposition"  # a full search turn saw nothing: move, then search again
    DONE = "done"


@dataclass
class Outcome:
    docked: bool = False
    undocked: bool = False
    reason: Optional[Failure] = None
    detail: str = ""
    retries: int = 0
    events: list = field(default_factory=list)  # (t_s, text)


class DockingSupervisor:
    def __init__(self, cfg: Config, initial_servo_deg: float = 0.0):
        self.cfg = cfg
        self.f = cfg.failure
        self.dm = DecisionMaker(cfg, initial_servo_deg)
        self.mode = Mode.RUN
        self.t = 0.0
        self.t_state = 0.0  # time in the current dm state (or mode)
        self._last_key: object = None
        self.seen_b = False
        self.retries = 0
        self.gate_passed = False
        self._gate: list[Features] = []
        self.gate_estimate: Optional[PoseEstimate] = None
        self._backout_cm = 0.0
        self._undock = False
        self._search_turn = 0.0  # body rotation commanded in the current Blind search, rad
        self._repo_cm = 0.0
        self.outcome: Optional[Outcome] = None
        self.events: list[tuple[float, str]] = []
        self._estimator = EntrancePoseEstimator(cfg)
        self._approach = ApproachCheck(cfg.camera.ky_px, cfg.benchmark.border_cm, self.f.approach_check_cm,
                                       self.f.approach_growth_share) if self.f.approach_check_cm > 0 else None
        self._heading = 0.0  # rad, integrated from the commanded turn rate (relative to the start)
        self._last_cmd = Command.stop(initial_servo_deg)
        self._unseen_s = 0.0  # since B was last seen
        self._ignored: list[tuple[float, float]] = []  # (bearing rad, until t_s) of false targets

    # ------------------------------------------------------------------ status
    @property
    def label(self) -> str:
        if self.mode in (Mode.GATE, Mode.BACKOUT, Mode.REPOSITION):
            return self.mode.value
        if self.outcome is not None and not self.outcome.docked:
            return "Undocked" if self.outcome.undocked else "Failed"
        return self.dm.state.label

    @property
    def done(self) -> bool:
        return self.outcome is not None

    def _finish(self, docked: bool = False, reason: Optional[Failure] = None, detail: str = "",
                undocked: bool = False) -> None:
        self.mode = Mode.DONE
        self.outcome = Outcome(docked, undocked, reason, detail, self.retries, list(self.events))
        self.events.append((self.t, "docked" if docked else ("undocked" if undocked else f"failed: {reason.value}")))

    def fault(self, detail: str) -> None:
        """A driver reported a fault: stop, fail with ``driver_fault``."""
        if not self.done:
            self._finish(reason=Failure.DRIVER_FAULT, detail=detail)

    def start_undock(self) -> None:
        """From docked: back out to R_g, then stop."""
        self._undock = True
        self.outcome = None
        self._enter_backout("undock")

    # ------------------------------------------------------------------ retries
    def _retry(self, reason: Failure, detail: str) -> None:
        if not self.f.enabled or self.retries >= self.f.max_retries:
            self._finish(reason=reason, detail=detail)
            return
        self.retries += 1
        self.events.append((self.t, f"retry {self.retries}/{self.f.max_retries} after {reason.value}: {detail}"))
        self._enter_backout(reason.value)

    def _enter_backout(self, why: str) -> None:
        self.mode = Mode.BACKOUT
        self._backout_cm = 0.0
        self.gate_passed = False
        self.t_state = 0.0

    def _backout(self, f: Features, dt: float) -> Command:
        d = self.cfg.decision
        at_rg = f.B_f and f.dl is not None and f.dl <= d.l_set_px + d.c4_px
        if at_rg or (self._undock and self._backout_cm > 0 and f.B_f and f.dl is not None and f.dl <= d.l_set_px):
            if self._undock:
                self._finish(undocked=True)
                return Command.stop(0.0)
            self.mode = Mode.RUN
            self.dm.restart(State.AIMING)
            self.t_state = 0.0
            return Command.stop(0.0)
        if self._backout_cm > self.f.backout_max_cm:
            if self._undock:
                self._finish(reason=Failure.LOST, detail=f"B not in view after backing out {self._backout_cm:.0f} cm")
                return Command.stop(0.0)
            # backed out blind and still nothing in view: search for it
            self.events.append((self.t, f"backed out {self._backout_cm:.0f} cm without seeing B: searching"))
            self.mode = Mode.RUN
            self.dm.restart(State.BLIND)
            self.t_state = 0.0
            return Command.stop(0.0)
        v = -self.f.backout_speed_cm_s
        self._backout_cm += abs(v) * dt
        w = 0.0
        if f.B_f and f.u_B is not None:
            w = self.dm.pid_w(self.cfg.camera.u0_px - f.u_B, dt)
        return Command(v, w, 0.0)

    # ------------------------------------------------------------------ gate
    def _gate_step(self, f: Features) -> Command:
        if not f.B_f:
            self._gate_missed += 1
            if self._gate_missed > self.f.gate_dwell_cycles:
                self._retry(Failure.GATE_FAILED, "B lost during the gate")
            return Command.stop(0.0)
        self._gate.append(f)
        if len(self._gate) < self.f.gate_dwell_cycles:
            return Command.stop(0.0)
        avg = _mean_features(self._gate)
        self._gate = []
        est = self._estimator.estimate(avg)
        self.gate_estimate = est
        if est is None:
            self._retry(Failure.GATE_FAILED, "no pose estimate")
            return Command.stop(0.0)
        ok = abs(est.lateral_cm) <= self.f.gate_lateral_cm and abs(est.heading_error_deg) <= self.f.gate_heading_deg
        self.events.append((self.t, f"gate: lateral {est.lateral_cm:+.2f} cm, heading {est.heading_error_deg:+.2f} deg "
                                    f"-> {'pass' if ok else 'fail'}"))
        if not ok:
            self._retry(Failure.GATE_FAILED, f"lateral {est.lateral_cm:+.2f} cm, heading {est.heading_error_deg:+.2f} deg")
            return Command.stop(0.0)
        self.gate_passed = True
        self.mode = Mode.RUN
        self.dm.restart(State.PARKING)
        self.t_state = 0.0
        return Command(self.cfg.decision.v_set_cm_s, 0.0, 0.0)

    # ------------------------------------------------------------------ step
    def _timeout_for(self, s: State) -> Optional[float]:
        f = self.f
        return {State.AIMING: f.aiming_timeout_s, State.ADISTANCE: f.adistance_timeout_s,
                State.ATANGENT: f.atangent_timeout_s, State.AROUND: f.around_timeout_s,
                State.PARKING: f.parking_timeout_s}.get(s)

    def step(self, feats: Features, servo_deg: float, dt: float, contact: bool = False) -> Command:
        """One cycle: features and servo read back in, the command out.  ``contact`` is the
        docking-confirmed signal (park line in sim, charging contact on hardware)."""
        self._heading += self._last_cmd.w_rad_s * dt
        feats = self._unless_ignored(feats, servo_deg)
        cmd = self._step(feats, servo_deg, dt, contact)
        self._last_cmd = cmd
        return cmd

    # ------------------------------------------------------------------ false targets
    def _bearing(self, f: Features, servo_deg: float) -> float:
        """B's bearing, rad, in the frame of the integrated heading (counter-clockwise)."""
        cam = self.cfg.camera
        return self._heading + math.radians(servo_deg) + math.atan((cam.u0_px - f.u_B) / cam.kx_px)

    def _unless_ignored(self, f: Features, servo_deg: float) -> Features:
        """``f``, or no B when it lies where a false target was found (while that is ignored)."""
        self._ignored = [(b, until) for b, until in self._ignored if until > self.t]
        if not f.B_f or f.u_B is None or not self._ignored:
            return f
        tol = math.radians(self.f.false_target_deg)
        here = self._bearing(f, servo_deg)
        if any(abs(math.remainder(here - b, 2 * math.pi)) < tol for b, _ in self._ignored):
            return Features.none()
        return f

    def _check_approach(self, f: Features, servo_deg: float, dt: float) -> bool:
        """Judge the B that Adistance drives toward; False (and the search resumed) when it is not
        the marker."""
        a = self._approach
        if a is None:
            return True
        self._unseen_s = 0.0 if f.B_f else self._unseen_s + dt
        # one approach: Adistance and the Aiming between, with B lost for a second at most
        if self.mode != Mode.RUN or self.dm.state not in (State.AIMING, State.ADISTANCE) or self._unseen_s > 1.0:
            a.reset()
            return True
        v = self._last_cmd.v_cm_s if self.dm.state == State.ADISTANCE else 0.0
        if a.update(f.dl if f.B_f else None, v, dt) is not False:
            return True
        self._ignored.append((self._bearing(f, servo_deg) if f.B_f and f.u_B is not None else self._heading,
                              self.t + self.f.false_target_hold_s))
        self.events.append((self.t, f"B not the marker: its border line went {a.dl0_px:.1f} -> {a.dl_now_px:.1f} px "
                                    f"over {a.travelled_cm:.0f} cm driven toward it (the marker's would be "
                                    f"x{a.expected:.2f}); ignored for {self.f.false_target_hold_s:.0f} s"))
        a.reset()
        self.dm.restart(State.BLIND)
        self.t_state = 0.0
        return False

    def _step(self, feats: Features, servo_deg: float, dt: float, contact: bool) -> Command:
        self.t += dt
        if self.done:
            return Command.stop(servo_deg)
        if feats.B_f:
            self.seen_b = True
        if self.f.enabled and self.t > self.f.total_timeout_s:
            self._finish(reason=Failure.TIMEOUT, detail=f"no docking within {self.f.total_timeout_s:.0f} s")
            return Command.stop(servo_deg)
        key = self.mode if self.mode != Mode.RUN else self.dm.state
        if key != self._last_key:
            if not (key == State.BLIND and self._last_key == Mode.REPOSITION):
                self.t_state = 0.0  # a search interrupted by repositioning goes on counting
            if key != State.BLIND:
                self._search_turn = 0.0
            self._last_key = key
        self.t_state += dt
        if self.mode == Mode.BACKOUT:
            return self._backout(feats, dt)
        if self.mode == Mode.GATE:
            return self._gate_step(feats)
        if self.mode == Mode.REPOSITION:
            if feats.B_f or self._repo_cm >= self.f.reposition_cm:
                self.mode = Mode.RUN
                self.dm.restart(State.BLIND)
                self._search_turn = 0.0
            else:
                self._repo_cm += self.f.backout_speed_cm_s * dt
                return Command(-self.f.backout_speed_cm_s, 0.0, servo_deg)
        if self.dm.state == State.PARKING and contact:
            self.dm.confirm_docked()
            self._finish(docked=True)
            return Command.stop(0.0)
        if not self._check_approach(feats, servo_deg, dt):
            return Command.stop(servo_deg)
        prev = self.dm.state
        cmd = self.dm.step(feats, servo_deg, dt)
        s = self.dm.state
        if s == State.PARKING and prev != State.PARKING and self.f.enabled and self.f.gate_enabled \
                and not self.gate_passed:
            self.dm.restart(prev)
            self.mode = Mode.GATE
            self._gate = [feats]
            self._gate_missed = 0
            return Command.stop(0.0)
        if not self.f.enabled:
            return cmd
        if s == State.BLIND:
            self._search_turn += abs(cmd.w_rad_s) * dt
            if self.f.reposition_cm > 0 and self._search_turn > 2 * math.pi + 0.5:
                # a whole turn and nothing: B may be right above us (< 20 cm); back off and look again
                self.events.append((self.t, f"search turn found nothing: backing off {self.f.reposition_cm:.0f} cm"))
                self.mode = Mode.REPOSITION
                self._repo_cm = 0.0
                self._search_turn = 0.0
                return Command.stop(servo_deg)
            if not self.seen_b and self.t_state > self.f.blind_timeout_s:
                self._finish(reason=Failure.DOCK_NOT_FOUND, detail=f"nothing seen in {self.t_state:.0f} s")
                return Command.stop(servo_deg)
            if self.seen_b and self.t_state > self.f.lost_timeout_s:
                self._finish(reason=Failure.LOST, detail=f"B lost for {self.t_state:.0f} s")
                return Command.stop(servo_deg)
        limit = self._timeout_for(s)
        if limit is not None and self.t_state > limit:
            reason = Failure.NO_CONTACT if s == State.PARKING else Failure.TIMEOUT
            self._retry(reason, f"{s.label} over {limit:.0f} s")
            return Command.stop(0.0)
        return cmd


def _mean_features(fs: list[Features]) -> Features:
    def m(name: str) -> Optional[float]:
        vals = [getattr(f, name) for f in fs if getattr(f, name) is not None]
        return float(np.mean(vals)) if len(vals) * 2 > len(fs) else None

    return Features(True, m("u_L"), m("u_B"), m("u_R"), m("dl"))

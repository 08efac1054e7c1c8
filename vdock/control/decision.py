"""The decision-making unit: six states, conditions C1-C5, Algorithm 1.

Pure code: features and the servo angle read back in, (v, w, servo) out.  No
clock and no I/O: ``dt_s`` is passed in.  Transitions follow model.md:

- Blind -> Aiming when B_f.
- Aiming -> Adistance when C1 and C2.
- Adistance -> Parking when C4 and C3; -> Atangent when C4 and not C3
  (V_side is latched here, Algorithm 1 line 10 read as eq. 1).
- Atangent -> Around when C1 and C5.
- Around -> Aiming when C3, or when the side metric has crossed zero within a
  cycle (a discrete arc can step over the dead band; without this the robot
  would circle on).
- Every state but Parking -> Blind when B is lost.
- Parking ends when docking is confirmed (:meth:`DecisionMaker.confirm_docked`).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Optional

from vdock.config import Config
from vdock.control.pid import PID
from vdock.control.servo_adjust import servo_adjust
from vdock.control.side import side_metric, v_side
from vdock.features import Features


class State(enum.IntEnum):
    """The paper's states, numbered as in Fig. 8."""

    BLIND = 0
    AIMING = 1
    ADISTANCE = 2
    ATANGENT = 3
    AROUND = 4
    PARKING = 5
    DOCKED = 6  # terminal: docking confirmed (not one of the paper's six)

    @property
    def label(self) -> str:
        return {0: "Blind", 1: "Aiming", 2: "Adistance", 3: "Atangent", 4: "Around", 5: "Parking",
                6: "Docked"}[int(self)]

@dataclass
class Command:
    """Algorithm 1's outputs: v_m, w_m, eps_sm."""

    v_cm_s: float
    w_rad_s: float
    servo_deg: float

    @staticmethod
    def stop(servo_deg: float) -> "Command":
        return Command(0.0, 0.0, servo_deg)


@dataclass
class Conditions:
    """C1-C5 as evaluated this cycle (None where a feature was missing)."""

    c1: Optional[bool] = None
    c2: Optional[bool] = None
    c3: Optional[bool] = None
    c4: Optional[bool] = None
    c5: Optional[bool] = None
    side_metric_px: Optional[float] = None


class DecisionMaker:
    def __init__(self, cfg: Config, initial_servo_deg: float = 0.0):
        self.cfg = cfg
        self.d = cfg.decision
        self.pid_w = PID.from_config(self.d.pid_w)
        self.pid_v = PID.from_config(self.d.pid_v)
        self.state = State.BLIND
        self.v_side = 0  # latched side, +1 right of the entrance
        self.eps_ls = initial_servo_deg  # last servo command (Blind holds it)
        self.conditions = Conditions()
        self._parking_blind = False
        self._sweep_phase = 0  # Blind search: 0 sweep left, 1 sweep right, 2 turn the body

    # ------------------------------------------------------------------ conditions
    def _conditions(self, f: Features, servo_deg: float) -> Conditions:
        d, cam = self.d, self.cfg.camera
        c = Conditions()
        c.c2 = abs(servo_deg) < d.c2_deg
        if f.B_f and f.u_B is not None:
            c.c1 = abs(cam.u0_px - f.u_B) < d.c1_px
            m = side_metric(f.u_L, f.u_B, f.u_R, cam.width_px)
            c.side_metric_px = m
            c.c3 = abs(m) < d.c3_px
        if f.B_f and f.dl is not None:
            c.c4 = abs(f.dl - d.l_set_px) < d.c4_px
        c.c5 = self.v_side != 0 and abs(servo_deg + 90.0 * self.v_side) < d.c5_deg
        return c

    def _transition(self, f: Features, c: Conditions) -> State:
        s = self.state
        if s in (State.PARKING, State.DOCKED):
            return s
        if not f.B_f:
            return State.BLIND
        if s == State.BLIND:
            return State.AIMING
        if s == State.AIMING:
            return State.ADISTANCE if (c.c1 and c.c2) else s
        if s == State.ADISTANCE:
            if c.c4:
                if c.c3:
                    return State.PARKING
                self.v_side = v_side(f.u_L, f.u_B, f.u_R, self.cfg.camera.width_px, self.d.c3_px)
                return State.ATANGENT
            return s
        if s == State.ATANGENT:
            return State.AROUND if (c.c1 and c.c5) else s
        if s == State.AROUND:
            m = c.side_metric_px
            crossed = m is not None and self.v_side != 0 and m * self.v_side < 0
            return State.AIMING if (c.c3 or crossed) else s
        return s

    # ------------------------------------------------------------------ step
    def step(self, f: Features, servo_deg: float, dt_s: float) -> Command:
        """One decision cycle: update the state from ``f``, return Algorithm 1's outputs.

        ``servo_deg`` is the servo angle read back (not the one commanded).
        """
        c = self._conditions(f, servo_deg)
        new = self._transition(f, c)
        if new != self.state:
            self._sweep_phase = 0
            if self.d.reset_pid_on_state_change:
                self.pid_w.reset()
                self.pid_v.reset()
            self.state = new
        self.conditions = c
        cmd = self._outputs(f, servo_deg, dt_s)
        lim = self.d.servo_limit_deg
        cmd.servo_deg = max(-lim, min(lim, cmd.servo_deg))
        self.eps_ls = cmd.servo_deg
        return cmd

    def _w_pid(self, f: Features, dt: float) -> float:
        if not f.B_f or f.u_B is None:
            return 0.0
        return self.pid_w(self.cfg.camera.u0_px - f.u_B, dt)

    def _outputs(self, f: Features, servo_deg: float, dt: float) -> Command:
        d, u0 = self.d, self.cfg.camera.u0_px
        s = self.state
        if s == State.BLIND:
            fc = self.cfg.failure
            if fc.search_sweep and self._sweep_phase < 2:
                # sweep the pan servo to both limits before turning the body
                lim = min(90.0, d.servo_limit_deg)
                target = lim if self._sweep_phase == 0 else -lim
                step = fc.sweep_rate_deg_s * dt
                delta = target - self.eps_ls
                if abs(delta) <= step:
                    self._sweep_phase += 1
                    return Command(0.0, 0.0, target)
                return Command(0.0, 0.0, self.eps_ls + (step if delta > 0 else -step))
            return Command(0.0, d.w_self_rad_s, self.eps_ls)
        if s == State.AIMING:
            return Command(0.0, self._w_pid(f, dt),
                           servo_adjust(self.eps_ls, 0.0, f.u_B, u0, d.servo_step_deg, d.servo_hold_px))
        if s == State.ADISTANCE:
            v = self.pid_v(d.l_set_px - f.dl, dt) if f.dl is not None else 0.0
            return Command(v, self._w_pid(f, dt), 0.0)
        if s == State.ATANGENT:
            return Command(0.0, self._w_pid(f, dt),
                           servo_adjust(self.eps_ls, -90.0 * self.v_side, f.u_B, u0, d.servo_step_deg,
                                        d.servo_hold_px))
        if s == State.AROUND:
            return Command(d.v_set_cm_s, self._w_pid(f, dt) - self.v_side * d.v_set_cm_s / d.r_g_cm,
                           -90.0 * self.v_side)
        if s == State.PARKING:
            # the last ~20 cm are blind (B is above the view); once lost, B does not come back,
            # and anything 'seen' after that is not B: drive on straight.  B within
            # parking_blind_v_px of the frame's top is as good as lost (its black band is cut)
            vb = f.vertices.get("B") if f.B_f else None
            if not f.B_f or (vb is not None and vb.v < d.parking_blind_v_px):
                self._parking_blind = True
            return Command(d.v_set_cm_s, 0.0 if self._parking_blind else self._w_pid(f, dt), 0.0)
        return Command.stop(self.eps_ls)  # DOCKED

    def restart(self, state: State) -> None:
        """Jump to ``state`` with fresh controllers (used by the supervisor's retries and gate)."""
        self.state = state
        self.pid_w.reset()
        self.pid_v.reset()
        self._parking_blind = False
        self._sweep_phase = 0
        if state not in (State.ATANGENT, State.AROUND):
            self.v_side = 0

    def confirm_docked(self) -> None:
        """Docking confirmed (contact signal on hardware, the park line in sim)."""
        self.state = State.DOCKED

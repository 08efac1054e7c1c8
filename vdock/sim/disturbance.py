"""Disturbances for robustness runs: feature noise, dropped frames, camera latency,
servo backlash and lag, wheel slip.  All seeded; all off by default."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Optional

import numpy as np

from vdock.features import Features, Vertex
from vdock.sim.pose_refresher import RobotState


@dataclass
class Disturbance:
    feature_noise_px: float = 0.0  # Gaussian, on u_L, u_B, u_R and dl
    drop_prob: float = 0.0  # a frame is lost (nothing seen)
    latency_cycles: int = 0  # features arrive this many cycles late
    servo_backlash_deg: float = 0.0  # play of the pan servo's gears
    servo_lag_s: float = 0.0  # first-order lag of the servo (0: it reaches the command within the cycle)
    slip: float = 0.0  # up to this fraction of the commanded motion is lost, per cycle
    seed: int = 0


class DisturbedSource:
    """Wraps a feature source with noise, drops and latency, then (given a tracker) the
    Kalman tracker, as on the robot where detections always pass through it."""

    def __init__(self, source, d: Disturbance, tracker=None):
        self.source, self.d = source, d
        self.rng = np.random.default_rng(d.seed)
        self.queue: deque = deque()
        self.tracker = tracker
        self._servo_prev: Optional[float] = None

    def features(self, robot: RobotState, servo_deg: float, t_s: float, dt_s: float) -> Features:
        f = self._disturbed(robot, servo_deg, t_s, dt_s)
        if self.tracker is None:
            return f
        from vdock.vision.tracker import camera_rate

        prev = servo_deg if self._servo_prev is None else self._servo_prev
        self._servo_prev = servo_deg
        return self.tracker.update(f, dt_s, camera_rate(robot.w_rad_s, servo_deg, prev, dt_s))

    def _disturbed(self, robot: RobotState, servo_deg: float, t_s: float, dt_s: float) -> Features:
        f = self.source.features(robot, servo_deg, t_s, dt_s)
        d = self.d
        if f.B_f and d.feature_noise_px > 0:
            n = lambda v: None if v is None else float(v + self.rng.normal(0, d.feature_noise_px))  # noqa: E731
            verts = {k: (None if p is None else Vertex(p.u, p.v)) for k, p in f.vertices.items()}
            f = Features(True, n(f.u_L), n(f.u_B), n(f.u_R), max(1.0, n(f.dl)), verts)
        if d.drop_prob > 0 and self.rng.random() < d.drop_prob:
            f = Features.none()
        if d.latency_cycles > 0:
            self.queue.append(f)
            if len(self.queue) <= d.latency_cycles:
                return Features.none()
            return self.queue.popleft()
        return f

    def close(self) -> None:
        close = getattr(self.source, "close", None)
        if close:
            close()


class SimServo:
    """The simulated pan servo: backlash, then first-order lag, toward the command."""

    def __init__(self, angle_deg: float, d: Optional[Disturbance] = None):
        self.angle = angle_deg
        self._out = angle_deg
        self.d = d or Disturbance()

    def step(self, cmd_deg: float, dt: float) -> float:
        b = self.d.servo_backlash_deg / 2.0
        target = self._out
        if cmd_deg - target > b:
            target = cmd_deg - b
        elif target - cmd_deg > b:
            target = cmd_deg + b
        self._out = target
        if self.d.servo_lag_s > 0:
            self.angle = target + (self.angle - target) * math.exp(-dt / self.d.servo_lag_s)
        else:
            self.angle = target  # eq. (10)
        return self.angle

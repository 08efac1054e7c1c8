"""Discrete PID with an output limit and anti-windup (Table 2's f_PID)."""

from __future__ import annotations

from typing import Optional

from vdock.config import PidConfig


class PID:
    """u = kp e + ki sum(e dt) + kd de/dt, clamped to +-limit.

    Anti-windup: the integrator is not advanced when the output is saturated
    in the direction the error would push it, and |ki I| never exceeds the
    limit on its own.  The derivative is zero on the first sample after a
    reset (no kick).
    """

    def __init__(self, kp: float, ki: float, kd: float, limit: Optional[float] = None):
        self.kp, self.ki, self.kd, self.limit = kp, ki, kd, limit
        self.reset()

    @staticmethod
    def from_config(c: PidConfig) -> "PID":
        return PID(c.kp, c.ki, c.kd, c.limit)

    def reset(self) -> None:
        self.integral = 0.0
        self.prev_error: Optional[float] = None

    def __call__(self, error: float, dt: float) -> float:
        deriv = 0.0 if self.prev_error is None or dt <= 0 else (error - self.prev_error) / dt
        self.prev_error = error
        trial = self.integral + error * dt
        out = self.kp * error + self.ki * trial + self.kd * deriv
        lim = self.limit
        if lim is None:
            self.integral = trial
            return out
        saturated = abs(out) > lim and (out > 0) == (error > 0)
        if not saturated:
            self.integral = trial
            if self.ki > 0:
                cap = lim / self.ki
                self.integral = max(-cap, min(cap, self.integral))
        out = self.kp * error + self.ki * self.integral + self.kd * deriv
        return max(-lim, min(lim, out))

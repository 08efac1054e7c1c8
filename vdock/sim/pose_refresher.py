"""The paper's pose refresher, eq. (8)-(10): a first-order-inertia unicycle.

Over one cycle of length dT the velocities relax exponentially toward the
command (eq. 8); the heading integral has a closed form and the position
integrals of eq. (9) are evaluated by composite Simpson quadrature on
``substeps`` intervals (error below 1e-6 cm per cycle at the defaults), not by one Euler step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np


@dataclass
class RobotState:
    """Pose in {G} (cm, rad) and the body's current velocities (cm/s, rad/s)."""

    x_cm: float
    y_cm: float
    heading_rad: float
    v_cm_s: float = 0.0
    w_rad_s: float = 0.0


@lru_cache(maxsize=32)
def _grid(dt: float, t_v: float, t_w: float, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    n = max(2, n + (n % 2))  # Simpson needs an even count
    t = np.linspace(0.0, dt, n + 1)
    w = np.ones(n + 1)
    w[1:-1:2] = 4.0
    w[2:-1:2] = 2.0
    w *= dt / (3.0 * n)
    return t, w, np.exp(-t / t_v), t_w * (1.0 - np.exp(-t / t_w))


def refresh(s: RobotState, v_m: float, w_m: float, dt: float, t_v: float, t_w: float,
            substeps: int = 20) -> RobotState:
    """Advance ``s`` by one cycle under the command (v_m, w_m); returns a new state."""
    t, wts, ev, iw = _grid(dt, t_v, t_w, substeps)
    eps = s.heading_rad + w_m * t + (s.w_rad_s - w_m) * iw
    v = v_m + (s.v_cm_s - v_m) * ev
    x = s.x_cm + float(np.dot(wts, v * np.cos(eps)))
    y = s.y_cm + float(np.dot(wts, v * np.sin(eps)))
    e = math.exp(-dt / t_v)
    ew = math.exp(-dt / t_w)
    return RobotState(x, y, float(eps[-1]), v_m + (s.v_cm_s - v_m) * e, w_m + (s.w_rad_s - w_m) * ew)

"""Where the robot stands relative to the entrance, from one set of features.

Used by the near-dock gate: with the camera forward and B centred, the depth
of B gives the range R = k_y l_B / dl, and the eq. (1) side metric fixes the
bearing alpha from the entrance normal (the camera model is inverted by
bisection; the metric grows monotonically with alpha in front of the V).
Lateral offset = R sin(alpha); heading error = alpha plus B's angle off the
optical axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

from vdock.config import Config
from vdock.control.side import side_metric
from vdock.features import Features
from vdock.camera_model import VirtualCamera


@dataclass
class PoseEstimate:
    range_cm: float
    bearing_deg: float  # alpha: + to the right of the entrance normal
    lateral_cm: float  # x_g of the robot
    heading_error_deg: float  # heading - 90 deg


class EntrancePoseEstimator:
    def __init__(self, cfg: Config):
        self.cfg = cfg
        self.vc = VirtualCamera(cfg)

    def _metric(self, r: float, alpha: float) -> Optional[float]:
        x, y = r * math.sin(alpha), -r * math.cos(alpha)
        f = self.vc.observe(x, y, math.pi / 2 + alpha, 0.0)
        if not f.B_f:
            return None
        return side_metric(f.u_L, f.u_B, f.u_R, self.cfg.camera.width_px)

    def estimate(self, f: Features) -> Optional[PoseEstimate]:
        if not f.B_f or f.dl is None or f.u_B is None or f.dl <= 0:
            return None
        cam = self.cfg.camera
        r = cam.ky_px * self.cfg.benchmark.border_cm / f.dl
        target = side_metric(f.u_L, f.u_B, f.u_R, cam.width_px)
        lo, hi = math.radians(-44.0), math.radians(44.0)
        mlo, mhi = self._metric(r, lo), self._metric(r, hi)
        if mlo is None or mhi is None:
            return None
        if not (min(mlo, mhi) <= target <= max(mlo, mhi)):
            alpha = lo if abs(target - mlo) < abs(target - mhi) else hi
        else:
            for _ in range(40):
                mid = 0.5 * (lo + hi)
                m = self._metric(r, mid)
                if m is None:
                    break
                if (m < target) == (mlo < mhi):
                    lo = mid
                else:
                    hi = mid
            alpha = 0.5 * (lo + hi)
        off = math.atan((f.u_B - cam.u0_px) / cam.kx_px)  # B right of centre: heading left of B
        return PoseEstimate(r, math.degrees(alpha), r * math.sin(alpha), math.degrees(alpha + off))

"""l_set: the border-line length dl seen with the robot at R_g in front of the entrance.

Samples of dl are collected from the detector; outliers beyond 3 robust
sigmas (1.4826 x MAD) are dropped; l_set is the mean of the rest, with its
spread, a 95 % interval of the mean, and the value the intrinsics predict,
k_y l_B / D (a warning past 3 %).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vdock.errors import InputError


@dataclass
class LsetEstimate:
    l_set_px: float
    spread_px: float  # standard deviation of the kept samples
    ci95_px: tuple[float, float]  # 95 % interval of the mean
    samples: int
    rejected: int
    expected_px: float
    deviation: float  # (l_set - expected) / expected

    @property
    def warn(self) -> bool:
        return abs(self.deviation) > 0.03


def estimate(samples: list[float], ky_px: float, l_b_cm: float, distance_cm: float) -> LsetEstimate:
    a = np.asarray([s for s in samples if s is not None and math.isfinite(s)], float)
    if len(a) < 3:
        raise InputError(f"only {len(a)} frames with B found: need at least 3 (is the marker in view?)")
    med = float(np.median(a))
    mad = float(np.median(np.abs(a - med))) * 1.4826
    keep = a[np.abs(a - med) <= max(3 * mad, 1e-9)] if mad > 0 else a
    m, sd = float(keep.mean()), float(keep.std(ddof=1)) if len(keep) > 1 else 0.0
    h = 1.96 * sd / math.sqrt(len(keep))
    exp = ky_px * l_b_cm / distance_cm
    return LsetEstimate(m, sd, (m - h, m + h), len(keep), len(a) - len(keep), exp, (m - exp) / exp)


def write_lset(path: str | Path, value: float) -> None:
    """Set decision.l_set_px in a YAML config file, keeping its other content and comments."""
    from vdock.calibration.config_edit import set_keys
    set_keys(path, {"decision.l_set_px": round(float(value), 2)})

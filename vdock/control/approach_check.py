"""Is the B the robot drives toward the marker?  Driving toward the marker makes its border grow.

Adistance (Algorithm 1) drives the robot along its line of sight to B, servo at 0 and B
centred, until the border line dl reaches l_set.  The border is ``border_cm`` tall, so at a
distance D it is dl = ky border_cm / D pixels long, and driving s cm toward it makes it
D / (D - s) times longer.  Something far behind the dock that passes for B (a poster across the
room; in sim the panorama, which is at infinity) keeps its size, and the robot would chase it
until the timeout.  After ``travel_cm`` of driving, a B whose dl grew (or, driving back, shrank)
by less than ``share`` of what the marker's would, in log terms, is not the marker.

Pure: the supervisor feeds it the features and the speed it commanded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np


def expected_growth(dl0_px: float, travel_cm: float, ky_px: float, border_cm: float) -> float:
    """How many times longer the marker's border line gets after driving ``travel_cm`` toward it
    (negative: away) from where it was ``dl0_px`` long.  A drive that would reach the marker
    counts as far as 4/5 of the way (5 times longer): Adistance stops long before, at l_set, so
    a target still that small there is not the marker."""
    d0 = ky_px * border_cm / dl0_px
    return d0 / (d0 - min(travel_cm, 0.8 * d0))


@dataclass
class ApproachCheck:
    """One approach's verdict: None while undecided, then True (the marker) or False (not).

    The growth is a least-squares line of log dl against the distance driven, over every frame
    of the approach: at 4 m the border line is ~10 px long and a frame's is a pixel or more off,
    too much for a ratio of two medians of a few frames (that judged 1 % of real approaches
    wrong in the noisy analytic evaluation)."""

    ky_px: float
    border_cm: float
    travel_cm: float = 100.0
    share: float = 0.4
    travelled_cm: float = field(default=0.0, init=False)
    dl0_px: Optional[float] = field(default=None, init=False)  # the line's, where the approach began
    dl_now_px: Optional[float] = field(default=None, init=False)  # and where it is judged
    expected: Optional[float] = field(default=None, init=False)
    verdict: Optional[bool] = field(default=None, init=False)

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.travelled_cm, self.dl0_px, self.dl_now_px, self.expected, self.verdict = 0.0, None, None, None, None
        self._s: list[float] = []
        self._log_dl: list[float] = []

    def update(self, dl_px: Optional[float], v_cm_s: float, dt_s: float) -> Optional[bool]:
        """One cycle: the border line seen now (None: not seen) after driving at ``v_cm_s``
        (forward positive) for ``dt_s``."""
        if self.verdict is not None:
            return self.verdict
        self.travelled_cm += v_cm_s * dt_s
        if dl_px is None or not math.isfinite(dl_px) or dl_px <= 0:
            return None
        self._s.append(self.travelled_cm)
        self._log_dl.append(math.log(dl_px))
        span = self._s[-1] - self._s[0]
        if abs(span) < self.travel_cm or len(self._s) < 5:
            return None
        b, a = np.polyfit(np.array(self._s), np.array(self._log_dl), 1)
        self.dl0_px, self.dl_now_px = math.exp(a + b * self._s[0]), math.exp(a + b * self._s[-1])
        self.expected = expected_growth(self.dl0_px, span, self.ky_px, self.border_cm)
        self.verdict = bool(b * span / math.log(self.expected) >= self.share)
        return self.verdict

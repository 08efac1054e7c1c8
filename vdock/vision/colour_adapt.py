"""Online adaptation of the colour classes to the current print and light (bounded).

The detector classifies each colour after normalising it against its own black and
white bands, by hue ranges and a saturation floor (``detector.red`` ... ``blue``,
``detector.norm_sat_min``).  A print's inks, a blur or a light can put one of its
colours near a range's edge or below the floor.  While the marker is tracked with
confidence, :class:`ColourAdapter` measures the normalised hue and saturation of each
of its four colours and widens that class towards them; when the marker has been
lost for ``detector.adapt_reset_s`` it returns to the configured classes.

Bounded, so that it can never drift to a clutter colour:

- only confident detections teach it: B with its banding and L or R, found in
  ``_MIN_RUN`` consecutive frames, with a border line of at least ``_MIN_DL_PX``;
- a class only widens (it never moves away from its configured hues), by at most
  ``detector.adapt_max_shift_deg`` on each side, and never into another class's
  configured range;
- the saturation floor only lowers, to ``detector.adapt_sat_floor`` at the least.

A pure core: the caller (the vision pipeline) passes frames and detections, and the
detector takes the classes through :meth:`MarkerDetector.set_colour_classes`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from vdock.vision.kernels import hue_sat

CLASSES = ("red", "yellow", "green", "blue")  # class ids 1-4, as in the detector's lookup table
_MIN_RUN = 3  # consecutive confident frames before the classes are taught
_MIN_DL_PX = 12.0  # a border line this long leaves a few pixels of each colour to measure
_MARGIN_DEG = 8.0  # an observed hue is kept this far inside its widened range
_EMA = 0.3  # weight of a new observation


@dataclass
class HueRange:
    """A hue class in degrees (0-360; lo > hi wraps through 0)."""

    lo: float
    hi: float

    def contains(self, h: float) -> bool:
        return self.lo <= h <= self.hi if self.lo <= self.hi else (h >= self.lo or h <= self.hi)


def _ang(a: float, b: float) -> float:
    """Signed smallest angle b - a in degrees."""
    return (b - a + 180.0) % 360.0 - 180.0


def lut_of(ranges: dict[str, HueRange]) -> np.ndarray:
    """The detector's lookup table (class id of each OpenCV hue 0-180) of ``ranges``."""
    lut = np.zeros(256, np.uint8)
    h = np.arange(181) * 2.0
    for i, name in enumerate(CLASSES, start=1):
        r = ranges[name]
        sel = (h >= r.lo) & (h <= r.hi) if r.lo <= r.hi else (h >= r.lo) | (h <= r.hi)
        lut[:181][sel] = i
    return lut


def configured_ranges(dcfg) -> dict[str, HueRange]:
    """The configured classes (``detector.<colour>.hue_lo/hi``, OpenCV units) in degrees."""
    return {n: HueRange(2.0 * getattr(dcfg, n).hue_lo, 2.0 * getattr(dcfg, n).hue_hi) for n in CLASSES}


def normalised(c: np.ndarray, k: np.ndarray, w: np.ndarray) -> tuple[float, float]:
    """Hue (deg) and saturation of colour ``c`` normalised to black ``k`` and white ``w`` (BGR)."""
    n = np.maximum((c - k) / np.maximum(w - k, 1.0), 0.0)
    h, s = hue_sat(float(n[0]), float(n[1]), float(n[2]))
    return float(h), float(s)


def _box(img: np.ndarray, x0: float, x1: float, y0: float, y1: float) -> Optional[np.ndarray]:
    """Median BGR of the pixels whose centres lie in [x0, x1] x [y0, y1], or None if empty."""
    H, W = img.shape[:2]
    xa, xb = max(0, math.ceil(x0)), min(W, math.floor(x1) + 1)
    ya, yb = max(0, math.ceil(y0)), min(H, math.floor(y1) + 1)
    if xb <= xa or yb <= ya:
        return None
    return np.median(img[ya:yb, xa:xb].reshape(-1, 3).astype(np.float64), axis=0)


def measure(img: np.ndarray, det) -> dict[str, tuple[float, float]]:
    """Normalised (hue, saturation) of each marker colour a detection shows, from the image
    beside its refined vertices: red between L (or the segment's end) and B, blue between B and
    R, green left of L, yellow right of R; black above and white below B's border line."""
    b = det.raw.get("B")
    if b is None:
        return {}
    dl = b.v_bottom - b.v
    rows = (b.v + 0.25 * dl, b.v + 0.75 * dl)
    k = _box(img, b.u - 3, b.u + 3, b.v - 0.45 * dl, b.v - 0.15 * dl)
    w = _box(img, b.u - 3, b.u + 3, b.v_bottom + 0.15 * dl, b.v_bottom + 0.45 * dl)
    if k is None or w is None:
        return {}
    out = {}
    red, blue = det.segments if det.segments is not None else (None, None)
    span = 0.4 * dl  # how far from a vertex the colours are sampled
    if red is not None:
        x_l = det.raw["L"].u if "L" in det.raw else red.x
        inner = min(span, 0.6 * (b.u - x_l))
        if inner >= 2:
            out["red"] = _box(img, b.u - 1 - inner, b.u - 2, *rows)
        if "L" in det.raw:
            out["green"] = _box(img, x_l - 2 - 0.5 * span, x_l - 2, det.raw["L"].v + 0.2 * dl,
                                det.raw["L"].v + 0.45 * dl)
    if blue is not None:
        x_r = det.raw["R"].u if "R" in det.raw else blue.x + blue.w
        inner = min(span, 0.6 * (x_r - b.u))
        if inner >= 2:
            out["blue"] = _box(img, b.u + 2, b.u + 1 + inner, *rows)
        if "R" in det.raw:
            out["yellow"] = _box(img, x_r + 2, x_r + 2 + 0.5 * span, det.raw["R"].v + 0.2 * dl,
                                 det.raw["R"].v + 0.45 * dl)
    return {n: normalised(c, k, w) for n, c in out.items() if c is not None}


class ColourAdapter:
    """The colour classes for the current light: taught by confident detections, bounded,
    reset when the marker is lost for ``reset_s``."""

    def __init__(self, dcfg):
        self.base = configured_ranges(dcfg)
        self.base_sat_min = float(dcfg.norm_sat_min)
        self.max_shift_deg = float(dcfg.adapt_max_shift_deg)
        self.sat_floor = min(float(dcfg.adapt_sat_floor), self.base_sat_min)
        self.reset_s = float(dcfg.adapt_reset_s)
        self.reset()

    def reset(self) -> None:
        self.hue: dict[str, Optional[float]] = {n: None for n in CLASSES}  # smoothed observations
        self.sat: dict[str, Optional[float]] = {n: None for n in CLASSES}
        self.run = 0
        self.lost_s = 0.0
        self.updates = 0

    # ------------------------------------------------------------------ state
    def ranges(self) -> dict[str, HueRange]:
        """The classes now: each configured range widened towards its observed hue, so that the
        hue lies ``_MARGIN_DEG`` inside it, by ``max_shift_deg`` at most on either side."""
        out = {}
        for n in CLASSES:
            r, h = self.base[n], self.hue[n]
            grow_lo = grow_hi = 0.0
            if h is not None:
                d_lo, d_hi = _ang(r.lo, h), _ang(h, r.hi)  # > 0: h is inside, past that end
                grow_lo = min(self.max_shift_deg, max(0.0, _MARGIN_DEG - d_lo))
                grow_hi = min(self.max_shift_deg, max(0.0, _MARGIN_DEG - d_hi))
            out[n] = HueRange(*self._clear_of_others(n, grow_lo, grow_hi))
        return out

    def _clear_of_others(self, name: str, grow_lo: float, grow_hi: float) -> tuple[float, float]:
        """The configured range of ``name`` grown by up to ``grow_lo`` / ``grow_hi`` degrees at its
        ends, stopping short of every other class's configured range."""
        r = self.base[name]
        others = [self.base[m] for m in CLASSES if m != name]
        step = 0.5
        lo, hi = r.lo, r.hi
        g = 0.0
        while g + step <= grow_lo and not any(o.contains((r.lo - g - step) % 360.0) for o in others):
            g += step
        lo = (r.lo - g) % 360.0
        g = 0.0
        while g + step <= grow_hi and not any(o.contains((r.hi + g + step) % 360.0) for o in others):
            g += step
        hi = (r.hi + g) % 360.0
        return lo, hi

    def sat_min(self) -> float:
        """The saturation floor now: lowered to 0.7 x the palest observed colour, not below the floor."""
        seen = [s for s in self.sat.values() if s is not None]
        if not seen:
            return self.base_sat_min
        return max(self.sat_floor, min(self.base_sat_min, 0.7 * min(seen)))

    def lut(self) -> np.ndarray:
        return lut_of(self.ranges())

    @property
    def adapted(self) -> bool:
        return any(v is not None for v in self.hue.values())

    # ------------------------------------------------------------------ updates
    def observe(self, img: np.ndarray, det, dt_s: float) -> bool:
        """Take one frame's detection; True when the classes changed (the caller re-reads them)."""
        f = det.features
        if not f.B_f:
            self.run = 0
            self.lost_s += dt_s
            if self.adapted and self.lost_s >= self.reset_s:
                self.reset()
                return True
            return False
        self.lost_s = 0.0
        confident = ("L" in det.raw or "R" in det.raw) and f.dl is not None and f.dl >= _MIN_DL_PX
        self.run = self.run + 1 if confident else 0
        if self.run < _MIN_RUN:
            return False
        before = (self.ranges(), self.sat_min())
        for n, (h, s) in measure(img, det).items():
            if s <= 0 or not self._plausible(n, h):
                continue
            ph, ps = self.hue[n], self.sat[n]
            self.hue[n] = h if ph is None else (ph + _EMA * _ang(ph, h)) % 360.0
            self.sat[n] = s if ps is None else ps + _EMA * (s - ps)
        self.updates += 1
        return (self.ranges(), self.sat_min()) != before

    def _plausible(self, name: str, h: float) -> bool:
        """An observation within reach of its configured class (else it is not that colour)."""
        r = self.base[name]
        return r.contains(h) or min(abs(_ang(r.lo, h)), abs(_ang(r.hi, h))) <= self.max_shift_deg + _MARGIN_DEG

"""Colour classes from views of the marker: the detector's HSV hue ranges for this site's light.

The marker is detected with the current classes; inside each detection the
four colour segments are sampled (rows in the middle of the colour band,
columns inset from the borders found; green and yellow, whose outer edges are
not features, from the panel geometry of benchmark.md: 4.93 cm beside 7.07 cm).
Each class's hue range is the 0.5-99.5 % span of its samples (circular, so red
may wrap through 0) widened by a margin; neighbouring classes that would
overlap meet half way between them.  Saturation and value floors come from the
darkest and palest colour samples, the white band's saturation ceiling from the
white band under the segments.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Optional

import cv2
import numpy as np

from vdock.errors import InputError

CLASSES = ("red", "yellow", "green", "blue")  # in hue order
OUTER_OVER_INNER = (12.0 - 7.071) / 7.071  # green / red and yellow / blue segment widths


@dataclass
class ColourSamples:
    hue: dict = field(default_factory=lambda: {c: [] for c in CLASSES})
    sat: dict = field(default_factory=lambda: {c: [] for c in CLASSES})
    val: dict = field(default_factory=lambda: {c: [] for c in CLASSES})
    white_sat: list = field(default_factory=list)  # saturation of the white band's pixels
    views: int = 0  # views with the marker found
    seen: int = 0  # views looked at

    def add_region(self, colour: str, hsv: np.ndarray, rows: tuple[int, int], cols: tuple[int, int]) -> None:
        r0, r1 = max(0, rows[0]), min(hsv.shape[0], rows[1])
        c0, c1 = max(0, cols[0]), min(hsv.shape[1], cols[1])
        if r1 <= r0 or c1 <= c0:
            return
        px = hsv[r0:r1, c0:c1].reshape(-1, 3)
        self.hue[colour].append(px[:, 0])
        self.sat[colour].append(px[:, 1])
        self.val[colour].append(px[:, 2])

    def count(self, colour: str) -> int:
        return int(sum(len(a) for a in self.hue[colour]))


def sample_detection(samples: ColourSamples, img: np.ndarray, det) -> None:
    """Add the colour-band pixels of a detection (raw VertexFits) to ``samples``."""
    fb = det.raw["B"]
    dl = fb.v_bottom - fb.v
    rows = (int(np.ceil(fb.v + 0.25 * dl)), int(np.floor(fb.v_bottom - 0.25 * dl)) + 1)
    if rows[1] <= rows[0]:
        return
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    ub = 0.5 * (fb.u + fb.u_bottom)

    def span(a: float, b: float) -> tuple[int, int]:  # inset a quarter from each end
        w = b - a
        return int(np.ceil(a + 0.25 * w)), int(np.floor(b - 0.25 * w)) + 1

    # the white band (4 cm under the 5 cm colour band) across the segments seen
    fl, fr = det.raw.get("L"), det.raw.get("R")
    wr = (int(np.ceil(fb.v_bottom + 0.2 * dl)), int(np.floor(fb.v_bottom + 0.6 * dl)) + 1)
    wc = span(0.5 * (fl.u + fl.u_bottom) if fl is not None else ub - 0.5 * dl,
              0.5 * (fr.u + fr.u_bottom) if fr is not None else ub + 0.5 * dl)
    if wr[1] > wr[0] and wc[1] > wc[0] and wr[0] >= 0 and wr[1] <= hsv.shape[0]:
        samples.white_sat.append(hsv[wr[0]:wr[1], max(0, wc[0]):wc[1], 1].ravel())
    if fl is not None:
        ul = 0.5 * (fl.u + fl.u_bottom)
        samples.add_region("red", hsv, rows, span(ul, ub))
        samples.add_region("green", hsv, rows, span(ul - OUTER_OVER_INNER * (ub - ul), ul))
    if fr is not None:
        ur = 0.5 * (fr.u + fr.u_bottom)
        samples.add_region("blue", hsv, rows, span(ub, ur))
        samples.add_region("yellow", hsv, rows, span(ur, ur + OUTER_OVER_INNER * (ur - ub)))


def collect(views: Iterable[tuple[str, np.ndarray]], detector) -> ColourSamples:
    s = ColourSamples()
    for _, img in views:
        s.seen += 1
        det = detector.detect(img)
        if det.features.B_f:
            s.views += 1
            sample_detection(s, img, det)
    return s


@dataclass
class ClassFit:
    colour: str
    samples: int
    hue_median: float
    hue_lo: float
    hue_hi: float
    sat_p2: float
    val_p2: float


def _circ(h: np.ndarray) -> tuple[float, np.ndarray]:
    """Circular centre of OpenCV hues (0-180) and the deviations from it in (-90, 90]."""
    ang = h.astype(np.float64) * (np.pi / 90.0)
    c = float(np.degrees(np.arctan2(np.sin(ang).mean(), np.cos(ang).mean())) / 2.0) % 180.0
    dev = (h - c + 90.0) % 180.0 - 90.0
    return c, dev


def fit_classes(s: ColourSamples, margin: float = 8.0, min_samples: int = 30) -> dict[str, ClassFit]:
    """Hue range and S/V floors per colour class; raises InputError naming a class with too few samples."""
    fits: dict[str, ClassFit] = {}
    for c in CLASSES:
        n = s.count(c)
        if n < min_samples:
            raise InputError(f"colour {c}: only {n} pixels sampled (need {min_samples}): show the marker face-on "
                             f"from closer, or in more views, with L and R in view")
        h = np.concatenate(s.hue[c]).astype(np.float64)
        centre, dev = _circ(h)
        lo, hi = np.percentile(dev, [0.5, 99.5])
        fits[c] = ClassFit(c, n, (centre + float(np.median(dev))) % 180.0, centre + lo - margin, centre + hi + margin,
                           float(np.percentile(np.concatenate(s.sat[c]), 2)),
                           float(np.percentile(np.concatenate(s.val[c]), 2)))
    # neighbours in hue order (cyclic) must not overlap: they meet half way
    for a, b in zip(CLASSES, CLASSES[1:] + CLASSES[:1]):
        fa, fb = fits[a], fits[b]
        gap = (fb.hue_lo - fa.hue_hi) % 180.0
        gap = gap - 180.0 if gap > 90.0 else gap
        if gap < 0:
            cut = fa.hue_hi + gap / 2.0
            if (fb.hue_median - fa.hue_median) % 180.0 < 2 * margin:
                raise InputError(f"colours {a} and {b} look alike in this light (hues {fa.hue_median:.0f} and "
                                 f"{fb.hue_median:.0f}): the classes cannot be told apart")
            fa.hue_hi, fb.hue_lo = cut - 0.5, cut + 0.5
    for f in fits.values():
        f.hue_lo, f.hue_hi = round(f.hue_lo % 180.0, 1), round(f.hue_hi % 180.0, 1)
    return fits


def floors(fits: dict[str, ClassFit], s: ColourSamples) -> dict[str, float]:
    """sat_min and val_min below the palest and darkest colour samples, white_sat_max above the
    white band's most saturated samples (a tinted light tints the white), within sane bounds."""
    sat = min(f.sat_p2 for f in fits.values())
    val = min(f.val_p2 for f in fits.values())
    out = {"sat_min": round(float(np.clip(0.6 * sat, 40, 200)), 1),
           "val_min": round(float(np.clip(0.5 * val, 15, 120)), 1)}
    if s.white_sat:
        w98 = float(np.percentile(np.concatenate(s.white_sat), 98))
        out["white_sat_max"] = round(float(np.clip(1.5 * w98 + 10.0, 40.0, min(160.0, out["sat_min"]))), 1)
    return out


def config_values(fits: dict[str, ClassFit], levels: Optional[dict[str, float]]) -> dict[str, float]:
    out: dict[str, float] = {}
    for c, f in fits.items():
        out[f"detector.{c}.hue_lo"] = float(f.hue_lo)
        out[f"detector.{c}.hue_hi"] = float(f.hue_hi)
    for k, v in (levels or {}).items():
        out[f"detector.{k}"] = float(v)
    return out

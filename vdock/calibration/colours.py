"""Colour classes from views of the marker: the detector's hue ranges for this site's print and light.

The detector classifies each colour after normalising it to the marker's own
black band above and white band below (vision/kernels.band_class), so these are
the hue ranges of *normalised* colours.  Each view is sampled where the marker is:

- where the detector (current classes) finds it: the four colour segments
  (rows in the middle of the colour band, columns inset from the borders found;
  green and yellow from the panel geometry of benchmark.md: 4.93 cm beside 7.07 cm);
- where it does not (a print or light the classes do not cover): by the band
  structure alone (:func:`find_by_bands`): the largest stretch of chromatic runs
  with a black band above and a white one below, optionally inside a region the
  user gives, split into its colour segments where the normalised hue jumps; a
  face-on view shows four, green, red, blue, yellow from left to right.

Each class's hue range is the 0.5-99.5 % span of its samples (circular, so red
may wrap through 0) widened by a margin; neighbouring classes that would overlap
meet half way between them.  The normalised-saturation floor comes from the
palest samples, the tinted-white ceiling from the white band under the segments.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Optional

import cv2
import numpy as np

from vdock.errors import InputError

CLASSES = ("red", "yellow", "green", "blue")  # in hue order
FACE_ORDER = ("green", "red", "blue", "yellow")  # left to right on a face-on marker
OUTER_OVER_INNER = (12.0 - 7.071) / 7.071  # green / red and yellow / blue segment widths


@dataclass
class ColourSamples:
    hue: dict = field(default_factory=lambda: {c: [] for c in CLASSES})  # normalised hue, OpenCV units
    sat: dict = field(default_factory=lambda: {c: [] for c in CLASSES})  # normalised saturation, 0..1
    white_sat: list = field(default_factory=list)  # saturation (0..1) of the white band's pixels
    views: int = 0  # views with the marker found by the detector
    found_by_bands: int = 0  # views where only the band structure found it
    seen: int = 0  # views looked at

    def add(self, colour: str, hue: np.ndarray, sat: np.ndarray) -> None:
        self.hue[colour].append(hue)
        self.sat[colour].append(sat)

    def count(self, colour: str) -> int:
        return int(sum(len(a) for a in self.hue[colour]))


def normalised_hue_sat(px: np.ndarray, k: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hue (OpenCV units 0-180) and saturation (0..1) of BGR pixels ``px`` (N x 3) after the
    detector's two-point normalisation (px - k) / (w - k) against black ``k`` and white ``w``."""
    n = np.clip((px.astype(np.float32) - k) / np.maximum(w - k, 1.0), 0.0, None)
    n = n / max(float(n.max()), 1e-6)
    hsv = cv2.cvtColor(n.reshape(-1, 1, 3).astype(np.float32), cv2.COLOR_BGR2HSV).reshape(-1, 3)
    return (hsv[:, 0] / 2.0) % 180.0, hsv[:, 1]


def _band_refs(img: np.ndarray, v_top: float, v_bot: float, cols: tuple[int, int]):
    """Median BGR of the black band above ``v_top`` and the white band below ``v_bot``
    (0.2-0.6 of the border length out), over ``cols``; None where the frame cuts them."""
    dl = v_bot - v_top
    H = img.shape[0]
    c0, c1 = max(0, cols[0]), min(img.shape[1], cols[1])
    kr = (int(np.ceil(v_top - 0.6 * dl)), int(np.floor(v_top - 0.2 * dl)) + 1)
    wr = (int(np.ceil(v_bot + 0.2 * dl)), int(np.floor(v_bot + 0.6 * dl)) + 1)
    if c1 <= c0 or kr[0] < 0 or wr[1] > H or kr[1] <= kr[0] or wr[1] <= wr[0]:
        return None
    k = np.median(img[kr[0]:kr[1], c0:c1].reshape(-1, 3), axis=0).astype(np.float32)
    w = np.median(img[wr[0]:wr[1], c0:c1].reshape(-1, 3), axis=0).astype(np.float32)
    return k, w, img[wr[0]:wr[1], c0:c1].reshape(-1, 3)


def _sample_region(samples: ColourSamples, img: np.ndarray, colour: str, rows: tuple[int, int],
                   cols: tuple[int, int], v_top: float, v_bot: float) -> None:
    r0, r1 = max(0, rows[0]), min(img.shape[0], rows[1])
    c0, c1 = max(0, cols[0]), min(img.shape[1], cols[1])
    refs = _band_refs(img, v_top, v_bot, (c0, c1))
    if r1 <= r0 or c1 <= c0 or refs is None:
        return
    k, w, white_px = refs
    h, sat = normalised_hue_sat(img[r0:r1, c0:c1].reshape(-1, 3), k, w)
    samples.add(colour, h, sat)
    wh = cv2.cvtColor(white_px.reshape(-1, 1, 3), cv2.COLOR_BGR2HSV).reshape(-1, 3)
    samples.white_sat.append(wh[:, 1] / 255.0)


def _span(a: float, b: float) -> tuple[int, int]:
    """Columns a..b inset a quarter from each end."""
    w = b - a
    return int(np.ceil(a + 0.25 * w)), int(np.floor(b - 0.25 * w)) + 1


def sample_detection(samples: ColourSamples, img: np.ndarray, det) -> None:
    """Add the colour-band pixels of a detection (raw VertexFits) to ``samples``."""
    fb = det.raw["B"]
    dl = fb.v_bottom - fb.v
    rows = (int(np.ceil(fb.v + 0.25 * dl)), int(np.floor(fb.v_bottom - 0.25 * dl)) + 1)
    if rows[1] <= rows[0]:
        return
    ub = 0.5 * (fb.u + fb.u_bottom)
    fl, fr = det.raw.get("L"), det.raw.get("R")
    if fl is not None:
        ul = 0.5 * (fl.u + fl.u_bottom)
        _sample_region(samples, img, "red", rows, _span(ul, ub), fb.v, fb.v_bottom)
        _sample_region(samples, img, "green", rows, _span(ul - OUTER_OVER_INNER * (ub - ul), ul), fb.v, fb.v_bottom)
    if fr is not None:
        ur = 0.5 * (fr.u + fr.u_bottom)
        _sample_region(samples, img, "blue", rows, _span(ub, ur), fb.v, fb.v_bottom)
        _sample_region(samples, img, "yellow", rows, _span(ur, ur + OUTER_OVER_INNER * (ur - ub)), fb.v, fb.v_bottom)


def find_by_bands(img: np.ndarray, cfg, region: Optional[tuple[int, int, int, int]] = None) -> Optional[dict]:
    """The marker's four colour segments found by the band structure alone, with no colour class:
    ``{colour: (x0, x1, y0, y1)}`` in full-resolution pixels (rows of the colour band), or None.

    Chromatic runs with a black band above and a white band below (the detector's relations,
    any hue) are gathered; the largest connected stretch of them (inside ``region`` when given)
    is the marker's colour band, and it is split where the normalised hue of neighbouring
    columns jumps by more than 30 deg.  Four pieces, face-on, are green, red, blue, yellow."""
    from vdock.vision.kernels import banded_runs

    d = cfg.detector
    if img.shape[0] < 16 or img.shape[1] < 16:  # too small to hold the marker's bands
        return None
    any_hue = np.ones(256, np.uint8)
    small = np.ascontiguousarray(cv2.resize(img, (img.shape[1] // 2, img.shape[0] // 2), interpolation=cv2.INTER_AREA))
    lab, kref, wref = banded_runs(small, any_hue, float(d.chroma_min), float(d.run_jump), float(d.black_ratio),
                                  float(d.black_white_ratio), float(d.white_ratio), 0.12, float(d.white_sat_max),
                                  float(d.white_cast_sat_max))
    mask = (lab > 0).astype(np.uint8)
    if region is not None:
        x0, y0, x1, y1 = (int(v) // 2 for v in region)
        keep = np.zeros_like(mask)
        keep[max(0, y0):max(0, y1), max(0, x0):max(0, x1)] = 1
        mask &= keep
    mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, np.ones((1, 3), np.uint8))
    n, cc, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        return None
    best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    x, y, w, h = (int(v) for v in stats[best, :4])
    if w < 8 or h < 2:
        return None
    hues = np.full(w, np.nan)
    for j in range(w):
        rows = np.nonzero(cc[y:y + h, x + j] == best)[0]
        if len(rows) < 2:
            continue
        r = y + rows
        k = kref[r, x + j].astype(np.float32).mean(axis=0)
        wt = wref[r, x + j].astype(np.float32).mean(axis=0)
        hh, _ = normalised_hue_sat(small[r, x + j].reshape(-1, 3).mean(axis=0, keepdims=True), k, wt)
        hues[j] = hh[0]
    cols = np.nonzero(np.isfinite(hues))[0]
    if len(cols) < 8:
        return None
    pieces, start = [], cols[0]
    for a, b in zip(cols[:-1], cols[1:]):
        jump = abs((hues[b] - hues[a] + 90.0) % 180.0 - 90.0)
        if b - a > 2 or jump > 15.0:  # 30 deg
            pieces.append((start, a))
            start = b
    pieces.append((start, cols[-1]))
    pieces = [p for p in pieces if p[1] - p[0] >= 1]
    if len(pieces) != 4:
        return None
    out = {}
    for name, (a, b) in zip(FACE_ORDER, pieces):
        out[name] = (2 * (x + a), 2 * (x + b + 1), 2 * y, 2 * (y + h))
    return out


def sample_by_bands(samples: ColourSamples, img: np.ndarray, pieces: dict) -> None:
    """Add the pixels of the segments :func:`find_by_bands` found to ``samples``."""
    for colour, (x0, x1, y0, y1) in pieces.items():
        hgt = y1 - y0
        rows = (int(np.ceil(y0 + 0.25 * hgt)), int(np.floor(y1 - 0.25 * hgt)) + 1)
        _sample_region(samples, img, colour, rows, _span(x0, x1), y0, y1)


def collect(views: Iterable[tuple[str, np.ndarray]], detector, cfg=None,
            region: Optional[tuple[int, int, int, int]] = None) -> ColourSamples:
    """Samples from every view: the detector's finds, else (with ``cfg``) the band structure's."""
    s = ColourSamples()
    for _, img in views:
        s.seen += 1
        det = detector.detect(img)
        full = det.features.B_f and "L" in det.raw and "R" in det.raw
        pieces = find_by_bands(img, cfg, region) if cfg is not None and not full else None
        if pieces is not None:  # the classes miss a segment (or all): the bands show all four
            s.found_by_bands += 1
            sample_by_bands(s, img, pieces)
        elif det.features.B_f and ("L" in det.raw or "R" in det.raw):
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
    sat_p2: float  # 2nd percentile of the normalised saturation, 0..1


def _circ(h: np.ndarray) -> tuple[float, np.ndarray]:
    """Circular centre of OpenCV hues (0-180) and the deviations from it in (-90, 90]."""
    ang = h.astype(np.float64) * (np.pi / 90.0)
    c = float(np.degrees(np.arctan2(np.sin(ang).mean(), np.cos(ang).mean())) / 2.0) % 180.0
    dev = (h - c + 90.0) % 180.0 - 90.0
    return c, dev


def fit_classes(s: ColourSamples, margin: float = 8.0, min_samples: int = 30) -> dict[str, ClassFit]:
    """Hue range and saturation floor per colour class; raises InputError naming a class with too few samples."""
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
                           float(np.percentile(np.concatenate(s.sat[c]), 2)))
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
    """``norm_sat_min`` below the palest normalised colour samples, ``white_cast_sat_max`` above
    the white band's most saturated samples (a tinted light tints the white), within sane bounds."""
    sat = min(f.sat_p2 for f in fits.values())
    out = {"norm_sat_min": round(float(np.clip(0.7 * sat, 0.1, 0.6)), 3)}
    if s.white_sat:
        w98 = float(np.percentile(np.concatenate(s.white_sat), 98))
        out["white_cast_sat_max"] = round(float(np.clip(1.3 * w98 + 0.05, 0.3, 0.8)), 3)
    return out


def config_values(fits: dict[str, ClassFit], levels: Optional[dict[str, float]]) -> dict[str, float]:
    out: dict[str, float] = {}
    for c, f in fits.items():
        out[f"detector.{c}.hue_lo"] = float(f.hue_lo)
        out[f"detector.{c}.hue_hi"] = float(f.hue_hi)
    for k, v in (levels or {}).items():
        out[f"detector.{k}"] = float(v)
    return out

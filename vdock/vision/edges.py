"""Subpixel step-edge location by the area (first-moment) method, and robust grouped line fits.

For a step between plateaus A and B sampled by area-averaging pixels (any
symmetric blur), the number of 'B' pixels in a window equals the distance
from the edge to the window's far end, so the edge position is exact without
a model of the blur.  Pixel centres are integers (OpenCV convention).
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from vdock.vision.kernels import fit_lines


def step_positions(profiles: np.ndarray, start: float, a: Optional[float] = None,
                   b: Optional[float] = None, plateau: int = 2) -> np.ndarray:
    """Edge positions for each row of ``profiles`` (N, K), samples at start .. start+K-1.

    ``a``/``b``: the plateau levels before/after the edge; estimated from the
    first/last ``plateau`` samples (median over rows) when not given.  Rows
    whose contrast is too small come back NaN.
    """
    p = profiles.astype(np.float32)
    k = p.shape[1]
    if a is None:
        a = float(p[:, :plateau].mean())
    if b is None:
        b = float(p[:, -plateau:].mean())
    d = b - a
    if abs(d) < 1e-6:
        return np.full(p.shape[0], np.nan)
    f = np.clip((p - a) / d, 0.0, 1.0)
    return (start + k - 0.5) - f.sum(axis=1)


def fit_lines_grouped(t: np.ndarray, e: np.ndarray, g: np.ndarray, n_groups: int, k: float = 3.0,
                      slope_prior: Optional[tuple] = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares lines e = c0 + c1 t for each group label in ``g``, one k-sigma refit.

    Returns (c0, c1, count, rms) per group, count and rms over the points kept;
    groups with no finite points have count 0.  ``slope_prior`` = (mean, ridge)
    arrays per group makes the slope a MAP estimate under a Gaussian prior:
    ridge = (point noise / prior sd)^2, 0 for no prior.  (The compiled
    :func:`vdock.vision.kernels.fit_lines`, which the detector calls inside its
    refinement.)
    """
    mean, ridge = (np.zeros(n_groups), np.zeros(n_groups)) if slope_prior is None else slope_prior
    return fit_lines(np.asarray(t, np.float64), np.asarray(e, np.float64), np.asarray(g, np.int64), int(n_groups),
                     float(k), np.asarray(mean, np.float64), np.asarray(ridge, np.float64))

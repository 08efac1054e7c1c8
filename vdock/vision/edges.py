"""Subpixel step-edge location by the area (first-moment) method, and robust line fits.

For a step between plateaus A and B sampled by area-averaging pixels (any
symmetric blur), the number of 'B' pixels in a window equals the distance
from the edge to the window's far end, so the edge position is exact without
a model of the blur.  Pixel centres are integers (OpenCV convention).
"""

from __future__ import annotations

from typing import Optional

import numpy as np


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


def _solve_sums(S: np.ndarray, ridge=None, prior=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lines from the per-group sums (n, t, e, tt, te), shape (G, 5); with a slope prior (see
    :func:`fit_lines_grouped`) the slope is the MAP estimate."""
    n, st, se, stt, ste = S.T
    nn = np.maximum(n, 1e-12)
    var = stt - st * st / nn
    cov = ste - st * se / nn
    if ridge is not None:
        var = var + ridge
        cov = cov + ridge * prior
    bad = var <= 1e-9
    var[bad] = 1.0
    cov[bad] = 0.0
    c1 = cov / var
    return (se - c1 * st) / nn, c1, n.copy()


def group_onehot(g: np.ndarray, n_groups: int) -> np.ndarray:
    """(n_groups, N) float64 indicator of the group labels ``g`` (reusable across fits)."""
    return (g[None, :] == np.arange(n_groups)[:, None]).astype(np.float64)


def fit_lines_grouped(t: np.ndarray, e: np.ndarray, g: np.ndarray, n_groups: int, k: float = 3.0,
                      onehot: Optional[np.ndarray] = None, slope_prior: Optional[tuple] = None
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares lines e = c0 + c1 t for each group label in ``g``, one k-sigma refit.

    Returns (c0, c1, count, rms) per group, count and rms over the points kept;
    groups with no finite points have count 0.  Per group: least squares, then
    once more without the points beyond k sigma; all groups' sums come from one product with the group
    indicator ``onehot`` (see :func:`group_onehot`), which a caller fitting the
    same groups again can pass in.  ``slope_prior`` = (mean, ridge) arrays per group
    makes the slope a MAP estimate under a Gaussian prior: ridge = (point noise /
    prior sd)^2, 0 for no prior.
    """
    ridge, prior = (None, None) if slope_prior is None else (slope_prior[1], slope_prior[0])
    oh = group_onehot(g, n_groups) if onehot is None else onehot
    ok = np.isfinite(e)
    w = ok.astype(np.float64)
    e0 = np.where(ok, e, 0.0)
    M = np.empty((len(t), 5))
    M[:, 0] = w
    np.multiply(t, w, out=M[:, 1])
    M[:, 2] = e0
    np.multiply(M[:, 1], t, out=M[:, 3])
    np.multiply(t, e0, out=M[:, 4])
    c0, c1, n = _solve_sums(oh @ M, ridge, prior)
    r = (e0 - (c0[g] + c1[g] * t)) * w
    r2 = r * r
    # the scale without each group's worst point: with it, one outlier among n points can never
    # stand out by more than (n - 1) / sqrt(n) sigma (under 3 for n <= 10)
    # (and a line through 3 points or fewer has no residual left to judge an outlier by)
    worst = (oh * r2).max(axis=1)
    scale = np.sqrt(np.maximum(oh @ r2 - worst, 0.0) / np.maximum(n - 3, 1))
    lim = np.where(n >= 4, np.maximum(k * scale, 0.15), np.inf)
    out = np.abs(r) > lim[g]
    if out.any():
        w2 = w.copy()
        w2[out] = 0.0
        n2 = oh @ w2
        use = (n2 >= 2) & (n2 < n)
        if use.any():
            c0b, c1b, _ = _solve_sums(oh @ (M * w2[:, None]), ridge, prior)
            c0[use], c1[use], n[use] = c0b[use], c1b[use], n2[use]
            r = (e0 - (c0[g] + c1[g] * t)) * np.where(use[g], w2, w)
            r2 = r * r
    return c0, c1, n, np.sqrt((oh @ r2) / np.maximum(n, 1))

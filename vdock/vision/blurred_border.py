"""A pair's borders under horizontal motion blur, by a model of the blurred colour band.

A horizontal motion blur spreads every vertical colour border into a ramp as wide as
the blur.  Once that is wider than a colour segment (a far or oblique panel under a
10-px blur), the ramps of L, B and R overlap and no window holds B's ramp alone: the
area method (:mod:`vdock.vision.edges`) then reads a mix of them, 1-3 px off (on clean
rendered pair views blurred by 12 px, a median of 0.9 px).

The model: a row of the colour band, in linear light, is the panels' piecewise
constant colours (background | green | red | blue | yellow | background) seen through
the pixel's footprint, a box as wide as the blur convolved with the pixel.  Its
breakpoints are the panel ends, L, B and R; a panel's end lies where its colour
segment's length says (the red and the blue are 7.07 of each panel's 12 cm,
benchmark.md).  For given breakpoints and blur the six colours are a linear least
squares solution; the breakpoints and the blur are fitted by Levenberg-Marquardt on
what that leaves (variable projection).  On the same clean views blurred by 12 px
it puts B 0.02-0.4 px from the truth, and it measures the blur itself.
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np
from numba import njit

PANEL_OVER_SEGMENT = 12.0 / 7.0710678118654755  # a panel's length over its red's (blue's)
_W_GRID = (1.0, 4.0, 8.0, 12.0, 16.0)  # blurs the fit starts from (px)
W_MAX_PX = 30.0
# the detector takes the model's borders from this blur on, where the model explains the band
# (its rms per sample within this share of B's colour step; see MarkerDetector._blurred_pair)
BLUR_MIN_PX = 5.0
FIT_RMS_MAX = 0.04


@njit(cache=True)
def _cdf(x, w):
    """The share of a pixel's footprint (a box ``w`` px wide convolved with the 1-px pixel)
    that lies right of a step ``x`` px left of the pixel's centre."""
    a, b = 0.5 * abs(w - 1.0), 0.5 * (w + 1.0)
    if x <= -b:
        return 0.0
    if x >= b:
        return 1.0
    h = 1.0 / max(w, 1.0)
    ramp = b - a
    if x <= -a:
        return h * (x + b) ** 2 / (2.0 * ramp)
    if x <= a:
        return h * ramp / 2.0 + h * (x + a)
    return 1.0 - h * (b - x) ** 2 / (2.0 * ramp)


@njit(cache=True)
def _residual(u, y, p, ratio, out, X):
    """What the best colours leave of the profile ``y`` (n x 3) at columns ``u`` for the
    breakpoints and blur ``p`` (u_L, u_B, u_R, w), into ``out`` (n * 3); returns its sum of
    squares, and the colours (6 x 3) into ``X``.  They solve the 6 x 6 normal equations
    (Cholesky, a small ridge for a piece outside the window, which has no column)."""
    n = u.shape[0]
    uL, uB, uR, w = p[0], p[1], p[2], p[3]
    e0, e4 = uB - ratio * (uB - uL), uB + ratio * (uR - uB)
    A = np.empty((n, 6))
    M = np.zeros((6, 6))
    rhs = np.zeros((6, 3))
    for i in range(n):
        c1 = _cdf(u[i] - e0, w)
        c2 = _cdf(u[i] - uL, w)
        c3 = _cdf(u[i] - uB, w)
        c4 = _cdf(u[i] - uR, w)
        c5 = _cdf(u[i] - e4, w)
        A[i, 0], A[i, 1], A[i, 2], A[i, 3], A[i, 4], A[i, 5] = 1.0 - c1, c1 - c2, c2 - c3, c3 - c4, c4 - c5, c5
        for k in range(6):
            a = A[i, k]
            if a == 0.0:
                continue
            for m in range(k, 6):
                M[k, m] += a * A[i, m]
            for ch in range(3):
                rhs[k, ch] += a * y[i, ch]
    tr = 0.0
    for k in range(6):
        tr += M[k, k]
    L = np.zeros((6, 6))
    for k in range(6):
        M[k, k] += 1e-9 * tr + 1e-12
        for m in range(k + 1, 6):
            M[m, k] = M[k, m]
    for k in range(6):  # Cholesky
        s = M[k, k]
        for m in range(k):
            s -= L[k, m] * L[k, m]
        L[k, k] = math.sqrt(max(s, 1e-300))
        for i in range(k + 1, 6):
            s = M[i, k]
            for m in range(k):
                s -= L[i, m] * L[k, m]
            L[i, k] = s / L[k, k]
    for ch in range(3):
        z = np.empty(6)
        for k in range(6):
            s = rhs[k, ch]
            for m in range(k):
                s -= L[k, m] * z[m]
            z[k] = s / L[k, k]
        for k in range(5, -1, -1):
            s = z[k]
            for m in range(k + 1, 6):
                s -= L[m, k] * X[m, ch]
            X[k, ch] = s / L[k, k]
    sse = 0.0
    for i in range(n):
        for ch in range(3):
            v = y[i, ch]
            for k in range(6):
                v -= A[i, k] * X[k, ch]
            out[i * 3 + ch] = v
            sse += v * v
    return sse


@njit(cache=True)
def fit_pair(u, y, uL, uB, uR, ratio, iters=20):
    """The model's breakpoints and blur fitted to the colour band's mean row ``y`` (n x 3,
    linear light) at columns ``u``, from the estimates ``uL`` < ``uB`` < ``uR``: returns
    (u_L, u_B, u_R, w, rms per sample).  Levenberg-Marquardt on the residual that the
    best colours leave, its Jacobian by forward differences (4 parameters)."""
    m = 3 * u.shape[0]
    r, rq = np.empty(m), np.empty(m)
    X = np.empty((6, 3))
    p = np.array([uL, uB, uR, 1.0])
    best = -1.0
    for w0 in _W_GRID:
        q = p.copy()
        q[3] = w0
        c = _residual(u, y, q, ratio, rq, X)
        if best < 0 or c < best:
            best, p = c, q
    c = _residual(u, y, p, ratio, r, X)
    lam = 1e-2
    J = np.zeros((m, 4))
    for _ in range(iters):
        for k in range(4):
            q = p.copy()
            q[k] += 1e-3
            _residual(u, y, q, ratio, rq, X)
            J[:, k] = (rq - r) / 1e-3
        Hs = J.T @ J
        g = J.T @ r
        moved = False
        step = np.zeros(4)
        while lam < 1e6:
            M = Hs.copy()
            for k in range(4):
                M[k, k] += lam * (Hs[k, k] + 1e-9)
            step = -np.linalg.solve(M, g)
            q = p + step
            q[3] = min(max(q[3], 0.0), W_MAX_PX)
            if q[0] < q[1] < q[2]:
                cq = _residual(u, y, q, ratio, rq, X)
                if cq < c:
                    p, c = q, cq
                    r[:] = rq
                    lam = max(lam / 3.0, 1e-6)
                    moved = True
                    break
            lam *= 10.0
        if not moved or np.abs(step).max() < 1e-3:
            break
    c = _residual(u, y, p, ratio, r, X)
    step_b = math.sqrt((X[2, 0] - X[3, 0]) ** 2 + (X[2, 1] - X[3, 1]) ** 2 + (X[2, 2] - X[3, 2]) ** 2)
    return p[0], p[1], p[2], p[3], math.sqrt(c / m), step_b


@njit(cache=True)
def band_profile(img, tone, r0, r1, c0, c1):
    """The mean of rows ``r0..r1-1`` over columns ``c0..c1-1`` of ``img`` in linear light
    (``tone``: the light of each level), (c1 - c0) x 3 in BGR."""
    out = np.zeros((c1 - c0, 3))
    for r in range(r0, r1):
        for c in range(c0, c1):
            for ch in range(3):
                out[c - c0, ch] += tone[img[r, c, ch]]
    out /= max(r1 - r0, 1)
    return out


def blurred_pair(img: np.ndarray, tone: np.ndarray, v_top: float, v_bottom: float, u_l: float, u_b: float,
                 u_r: float, reach_px: float = 30.0) -> Optional[tuple[float, float, float, float, float, float]]:
    """(u_L, u_B, u_R, blur_px, rms, B's step) of the pair whose colour band spans rows ``v_top`` to
    ``v_bottom`` at B, from the estimates ``u_l`` < ``u_b`` < ``u_r`` (raw pixels); u_L (u_R) is
    NaN where its ramp is not inside the window.  None when the band is too short or the
    window leaves the frame, or when the band shows no blur (a 2-px blur explains it better
    than an 8-px one at the estimates).  The fit uses the band's middle
    rows and columns out to each panel's estimated end plus 10 px (at most ``reach_px``)."""
    H, W = img.shape[:2]
    h = v_bottom - v_top
    r0, r1 = int(round(v_top + 0.3 * h)), int(round(v_top + 0.7 * h)) + 1
    if h < 4 or r0 < 0 or r1 > H:
        return None
    s_l, s_r = max(u_b - u_l, 1.0), max(u_r - u_b, 1.0)
    c0 = int(math.floor(u_b - min(1.75 * s_l + 10.0, reach_px)))
    c1 = int(math.ceil(u_b + min(1.75 * s_r + 10.0, reach_px))) + 1
    c0, c1 = max(c0, 0), min(c1, W)
    if c1 - c0 < 8:
        return None
    y = band_profile(img, tone, r0, r1, c0, c1)
    u = np.arange(c0, c1, dtype=np.float64)
    scratch, colours = np.empty(3 * len(u)), np.empty((6, 3))
    sharp = _residual(u, y, np.array([u_b - s_l, u_b, u_b + s_r, 2.0]), PANEL_OVER_SEGMENT, scratch, colours)
    wide = _residual(u, y, np.array([u_b - s_l, u_b, u_b + s_r, 8.0]), PANEL_OVER_SEGMENT, scratch, colours)
    if wide >= sharp:  # no blur to speak of: the area method's border stands, and the fit's time is saved
        return None
    fl, fb, fr, w, rms, step = fit_pair(u, y, u_b - s_l, u_b, u_b + s_r, PANEL_OVER_SEGMENT)
    # L or R beyond the window's reach (or its ramp not wholly inside) is not measured by the fit
    inside = lambda x: c0 + 0.5 * w + 1.0 <= x <= c1 - 1 - 0.5 * w - 1.0  # noqa: E731
    return (fl if inside(fl) else math.nan), fb, (fr if inside(fr) else math.nan), w, rms, step

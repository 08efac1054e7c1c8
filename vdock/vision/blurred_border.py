"""B (and L, R) by a model of the marker's bands, blurred or not.

A horizontal motion blur spreads every vertical colour border into a ramp as wide as
the blur.  Once that is wider than a colour segment (a far or oblique panel under a
10-px blur), the ramps of L, B and R overlap and no window holds B's ramp alone: the
area method (:mod:`vdock.vision.edges`) then reads a mix of them, 1-3 px off (on clean
rendered pair views blurred by 12 px, a median of 0.9 px).  A silhouette's window holds a
background of unknown colour too, which a blur mixes into its ramp.

The model: a band row, in linear light, is piecewise-constant colours seen through the
pixel's footprint, a box as wide as the blur convolved with the pixel.  A pair's colour
band is background | green | red | blue | yellow | background; a silhouette's colour band
background | blue | yellow | background and its black and white bands background |
black or white | background (mirrored for an S2), or, where those bands run on past the
colour's border, with the other panel beside B nearly edge-on.  A panel's end lies where
its segment's length says (the red and the blue are 7.07 of each panel's 12 cm,
benchmark.md).  For given breakpoints and blur the colours are a linear least-squares
solution; the breakpoints and the blur are fitted by Levenberg-Marquardt on what that
leaves (variable projection).  On the clean pair views blurred by 12 px it puts B
0.02-0.4 px from the truth, and it measures the blur itself.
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
# a silhouette's model: its window reaches this far over the background, and it is taken up
# to a blur of SILHOUETTE_BLUR_MAX_PX (a plateau of the background of 6 px left in the window)
BACKGROUND_REACH_PX = 16.0
SILHOUETTE_BLUR_MAX_PX = 20.0
# a silhouette whose black and white bands run on this far past its colour's border over the
# background's side has the other panel beside it, nearly edge-on (real light, seeds 0-5: the
# colour's border minus the bands' end had a median of -0.15 px on 931 true silhouettes, 95 %
# under 0.46 px, and 1.8 px on 85 S3 views taken as silhouettes, 75 % over 0.75 px)
HIDDEN_PANEL_PX = 0.75
HIDDEN_RED_MIN_PX = 0.5  # the narrowest hidden red (blue) the model takes


@njit(cache=True, inline="always")
def _footprint(w):
    """The constants of a pixel's footprint under a blur ``w`` (a box ``w`` px wide convolved
    with the 1-px pixel): the half-widths of its plateau and support, its height, and
    height / (2 x ramp width)."""
    a, b = 0.5 * abs(w - 1.0), 0.5 * (w + 1.0)
    h = 1.0 / max(w, 1.0)
    return a, b, h, h / (2.0 * max(b - a, 1e-12))  # (no ramp at w = 0: its branch is never reached)


@njit(cache=True, inline="always")
def _cdf_of(x, a, b, h, k):
    """The share of the footprint (:func:`_footprint`) that lies right of a step ``x`` px left
    of the pixel's centre."""
    if x <= -b:
        return 0.0
    if x >= b:
        return 1.0
    if x <= -a:
        return k * (x + b) * (x + b)
    if x <= a:
        return 0.5 * h * (b - a) + h * (x + a)
    return 1.0 - k * (b - x) * (b - x)


@njit(cache=True)
def _cdf(x, w):
    """:func:`_cdf_of` under a blur ``w``."""
    a, b, h, k = _footprint(w)
    return _cdf_of(x, a, b, h, k)


@njit(cache=True)
def _pieces(u, y, edges, P, w, out, o, kb, A, M, rhs, L, X, z):
    """What the best piecewise-constant colours (pieces between ``edges``, seen through the
    footprint of a blur ``w``) leave of the profile ``y`` (n x 3) at columns ``u``, into
    ``out[o:o + 3n]``; returns its sum of squares and the colour step (the norm of the
    colours' difference) across edge ``kb``.  The colours solve the normal equations
    (Cholesky; a small ridge for a piece outside the window, which has no column); the step's
    colours are clamped to the scale of light (0-255), so it is at most 442.  ``P``: the
    number of pieces (the first P - 1 of ``edges``); ``A`` ... ``z``: workspace."""
    n = u.shape[0]
    for k in range(P):
        for m in range(P):
            M[k, m] = 0.0
            L[k, m] = 0.0
        for ch in range(3):
            rhs[k, ch] = 0.0
    fa, fb, fh, fk = _footprint(w)
    for i in range(n):
        prev = 1.0
        for k in range(P - 1):
            c = _cdf_of(u[i] - edges[k], fa, fb, fh, fk)
            A[i, k] = prev - c
            prev = c
        A[i, P - 1] = prev
        for k in range(P):
            a = A[i, k]
            if a == 0.0:
                continue
            for m in range(k, P):
                M[k, m] += a * A[i, m]
            for ch in range(3):
                rhs[k, ch] += a * y[i, ch]
    tr = 0.0
    for k in range(P):
        tr += M[k, k]
    for k in range(P):
        M[k, k] += 1e-9 * tr + 1e-12
    for k in range(P):
        s = M[k, k]
        for m in range(k):
            s -= L[k, m] * L[k, m]
        L[k, k] = math.sqrt(max(s, 1e-300))
        for i in range(k + 1, P):
            s = M[k, i]
            for m in range(k):
                s -= L[i, m] * L[k, m]
            L[i, k] = s / L[k, k]
    for ch in range(3):
        for k in range(P):
            s = rhs[k, ch]
            for m in range(k):
                s -= L[k, m] * z[m]
            z[k] = s / L[k, k]
        for k in range(P - 1, -1, -1):
            s = z[k]
            for m in range(k + 1, P):
                s -= L[m, k] * X[m, ch]
            X[k, ch] = s / L[k, k]
    sse = 0.0
    for i in range(n):
        for ch in range(3):
            v = y[i, ch]
            for k in range(P):
                v -= A[i, k] * X[k, ch]
            out[o + i * 3 + ch] = v
            sse += v * v
    # B's step from the colours as light can be (0-255): a piece squeezed to a pixel or two under
    # a wide blur takes a colour far outside that, whose step no rms test could then fail
    step = 0.0
    for ch in range(3):
        step += (min(max(X[kb, ch], 0.0), 255.0) - min(max(X[kb + 1, ch], 0.0), 255.0)) ** 2
    return sse, math.sqrt(step)


@njit(cache=True)
def _residual(mode, u, ys, p, ratio, out, ws):
    """The model's residual into ``out``; returns its sum of squares and B's colour step (the
    largest over the bands; for ``mode`` 2 the colour band's).  ``ws``: :func:`_workspace`; its
    last array takes the silhouette's colours: black band, its own colour, white band and (``mode``
    3) the other panel's colour seen edge-on beside B, NaN without it (BGR, linear light).  A
    blur mixes the background into every column next to B; these are what lies under the blur.

    ``mode`` 0, a pair: ``p`` = (u_L, u_B, u_R, w), one band ``ys[0]`` (background | green |
    red | blue | yellow | background).  The others are a silhouette whose panel lies right of
    B, its colour band ``ys[0]`` and its black and white bands ``ys[1]``, ``ys[2]``: ``mode`` 1,
    ``p`` = (u_B, u_R, w), the colour band background | blue | yellow | background and each of
    the others background | black or white | background from B to the panel's end; ``mode`` 2,
    ``p`` = (u_B, u_R, u_e, w), the same with the black and white bands' near end ``u_e`` free;
    ``mode`` 3, ``p`` = (s, u_B, u_R, w), the other panel beside B, its red ``s`` px wide (seen
    nearly edge-on): background | green | red | blue | yellow | background, the black and white
    bands over both panels."""
    A, M, rhs, L, X, z, e, C = ws
    n = u.shape[0]
    if mode == 0 or mode == 3:
        if mode == 0:
            uL, uB, uR, w = p[0], p[1], p[2], p[3]
        else:
            uB, uR, w = p[1], p[2], p[3]
            uL = uB - p[0]
        oL, oR = uB - ratio * (uB - uL), uB + ratio * (uR - uB)
        e[0], e[1], e[2], e[3], e[4] = oL, uL, uB, uR, oR
        s0, t0 = _pieces(u, ys[0], e, 6, w, out, 0, 2, A, M, rhs, L, X, z)
        if mode == 0:
            return s0, t0
        C[1], C[3] = X[3], X[2]  # (background | green | red | own colour | ...)
        e[1] = oR
        s1, t1 = _pieces(u, ys[1], e, 3, w, out, 3 * n, 0, A, M, rhs, L, X, z)
        C[0] = X[1]
        s2, t2 = _pieces(u, ys[2], e, 3, w, out, 6 * n, 0, A, M, rhs, L, X, z)
        C[2] = X[1]
        return s0 + s1 + s2, max(t0, max(t1, t2))
    uB, uR, w = p[0], p[1], (p[2] if mode == 1 else p[3])
    ue = p[2] if mode == 2 else uB
    uo = uB + ratio * (uR - uB)
    e[0], e[1], e[2] = uB, uR, uo
    s0, t0 = _pieces(u, ys[0], e, 4, w, out, 0, 0, A, M, rhs, L, X, z)
    C[1] = X[1]  # (background | own colour | ...)
    C[3] = np.nan
    e[0], e[1] = ue, uo
    s1, t1 = _pieces(u, ys[1], e, 3, w, out, 3 * n, 0, A, M, rhs, L, X, z)
    C[0] = X[1]
    s2, t2 = _pieces(u, ys[2], e, 3, w, out, 6 * n, 0, A, M, rhs, L, X, z)
    C[2] = X[1]
    return s0 + s1 + s2, (t0 if mode == 2 else max(t0, max(t1, t2)))


@njit(cache=True)
def _valid(mode, q):
    """``q`` within the model's order (and a hidden panel's red no narrower than nothing)."""
    if mode == 0:
        return q[0] < q[1] < q[2]
    if mode == 1:
        return q[0] < q[1]
    if mode == 2:
        return q[0] < q[1] and q[2] < q[1]
    return q[0] >= 0.0 and q[1] < q[2]


@njit(cache=True)
def _workspace(n):
    """The arrays :func:`_pieces` works in, for ``n`` columns and up to 6 pieces, the edges, and
    the colours of a silhouette's bands (:func:`_residual`)."""
    return (np.empty((n, 6)), np.zeros((6, 6)), np.zeros((6, 3)), np.zeros((6, 6)), np.zeros((6, 3)), np.zeros(6),
            np.zeros(5), np.full((4, 3), np.nan))


@njit(cache=True)
def _solve_small(M, n, x):
    """Solve the n x n system in ``M``'s first n columns for its last (Gaussian elimination with
    partial pivoting, in place) into ``x``; False when it is singular."""
    for c in range(n):
        piv = c
        for r_ in range(c + 1, n):
            if abs(M[r_, c]) > abs(M[piv, c]):
                piv = r_
        if M[piv, c] == 0.0 or not math.isfinite(M[piv, c]):
            return False
        if piv != c:
            for k in range(c, n + 1):
                M[c, k], M[piv, k] = M[piv, k], M[c, k]
        for r_ in range(c + 1, n):
            f = M[r_, c] / M[c, c]
            for k in range(c, n + 1):
                M[r_, k] -= f * M[c, k]
    for c in range(n - 1, -1, -1):
        s = M[c, n]
        for k in range(c + 1, n):
            s -= M[c, k] * x[k]
        x[c] = s / M[c, c]
    return True


@njit(cache=True)
def _fit(mode, u, ys, p0, ratio, iters=20, grid=True):
    """Levenberg-Marquardt on the residual the best colours leave (its Jacobian by forward
    differences), from the estimates ``p0``: with ``grid``, the blur (last) tried at each of
    ``_W_GRID`` first.  Returns the parameters, the rms per sample, B's colour step and the
    colours of a silhouette's bands (:func:`_residual`'s last workspace array) there."""
    npar = p0.shape[0]
    m = 3 * u.shape[0] * (1 if mode == 0 else 3)
    ws = _workspace(u.shape[0])
    r, rq = np.empty(m), np.empty(m)
    p = p0.copy()
    best = -1.0
    if grid:
        for w0 in _W_GRID:
            q = p0.copy()
            q[npar - 1] = w0
            c, _ = _residual(mode, u, ys, q, ratio, rq, ws)
            if best < 0 or c < best:
                best, p = c, q
    c, step_b = _residual(mode, u, ys, p, ratio, r, ws)
    colours = ws[7].copy()
    lam = 1e-2
    # the normal equations by plain loops (a 3-4 parameter system: BLAS's and LAPACK's calls
    # cost more than their work)
    J = np.zeros((npar, m))
    Hs, g, M, step = np.zeros((npar, npar)), np.zeros(npar), np.zeros((npar, npar + 1)), np.zeros(npar)
    for _ in range(iters):
        for k in range(npar):
            q = p.copy()
            q[k] += 1e-3
            _residual(mode, u, ys, q, ratio, rq, ws)
            for i in range(m):
                J[k, i] = (rq[i] - r[i]) / 1e-3
        for a in range(npar):
            s = 0.0
            for i in range(m):
                s += J[a, i] * r[i]
            g[a] = s
            for b in range(a, npar):
                s = 0.0
                for i in range(m):
                    s += J[a, i] * J[b, i]
                Hs[a, b] = s
                Hs[b, a] = s
        moved = False
        while lam < 1e6:
            for a in range(npar):
                for b in range(npar):
                    M[a, b] = Hs[a, b]
                M[a, a] += lam * (Hs[a, a] + 1e-9)
                M[a, npar] = -g[a]
            if not _solve_small(M, npar, step):
                lam *= 10.0
                continue
            q = p + step
            q[npar - 1] = min(max(q[npar - 1], 0.0), W_MAX_PX)
            if mode == 3:
                q[0] = max(q[0], 0.0)
            if _valid(mode, q):
                cq, sq = _residual(mode, u, ys, q, ratio, rq, ws)
                if cq < c:
                    p, c, step_b = q, cq, sq
                    r[:] = rq
                    colours[:] = ws[7]
                    lam = max(lam / 3.0, 1e-6)
                    moved = True
                    break
            lam *= 10.0
        if not moved or np.abs(step).max() < 1e-2:
            break
    return p, math.sqrt(c / m), step_b, colours


@njit(cache=True)
def fit_pair(u, y, uL, uB, uR, ratio, iters=20):
    """The pair model's (u_L, u_B, u_R, w, rms per sample, B's step), fitted to the colour
    band's mean row ``y`` (n x 3, linear light) at columns ``u`` from the estimates ``uL`` <
    ``uB`` < ``uR``."""
    ys = np.zeros((1, y.shape[0], 3))
    ys[0] = y
    p, rms, step, _ = _fit(0, u, ys, np.array([uL, uB, uR, 1.0]), ratio, iters, True)  # (all arguments: one compilation)
    return p[0], p[1], p[2], p[3], rms, step


@njit(cache=True)
def fit_silhouette(u, yc, yk, yw, uB, uR, ratio, iters=20):
    """The silhouette model's (u_B, u_R, w, rms per sample, B's step) fitted to the mean rows of
    the colour, black and white bands (n x 3 each, linear light) at columns ``u``, the panel
    right of B, from the estimates ``uB`` < ``uR``."""
    ys = np.zeros((3, yc.shape[0], 3))
    ys[0], ys[1], ys[2] = yc, yk, yw
    p, rms, step, _ = _fit(1, u, ys, np.array([uB, uR, 1.0]), ratio, iters, True)
    return p[0], p[1], p[2], rms, step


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


@njit(cache=True)
def _pair_in(img, tone, r0, r1, c0, c1, u_b, s_l, s_r, ratio):
    """The pair's model on the mean of rows ``r0..r1-1`` over columns ``c0..c1-1``, from B at
    ``u_b`` with its red ``s_l`` and its blue ``s_r`` px wide: :func:`fit_pair`'s output, or
    all NaN where the band shows no blur (a 2-px blur explains it better than an 8-px one at
    the estimates; then the fit's time is saved)."""
    y = band_profile(img, tone, r0, r1, c0, c1)
    n = c1 - c0
    u = np.empty(n)
    for i in range(n):
        u[i] = c0 + i
    ys = np.zeros((1, n, 3))
    ys[0] = y
    scratch, ws = np.empty(3 * n), _workspace(n)
    sharp, _ = _residual(0, u, ys, np.array([u_b - s_l, u_b, u_b + s_r, 2.0]), ratio, scratch, ws)
    wide, _ = _residual(0, u, ys, np.array([u_b - s_l, u_b, u_b + s_r, 8.0]), ratio, scratch, ws)
    if wide >= sharp:
        return np.nan, np.nan, np.nan, np.nan, np.nan, np.nan
    return fit_pair(u, y, u_b - s_l, u_b, u_b + s_r, ratio)


def blurred_pair(img: np.ndarray, tone: np.ndarray, v_top: float, v_bottom: float, u_l: float, u_b: float,
                 u_r: float, reach_px: float = 30.0) -> Optional[tuple[float, float, float, float, float, float]]:
    """(u_L, u_B, u_R, blur_px, rms, B's step) of the pair whose colour band spans rows ``v_top`` to
    ``v_bottom`` at B, from the estimates ``u_l`` < ``u_b`` < ``u_r`` (raw pixels); u_L (u_R) is
    NaN where its ramp is not inside the window.  None when the band is too short or the
    window leaves the frame, or when the band shows no blur (a 2-px blur explains it better
    than an 8-px one at the estimates).  The fit uses the band's middle
    rows and columns out to each panel's estimated end plus 10 px (at most ``reach_px``)."""
    H, W = img.shape[:2]
    v_top, v_bottom, u_l, u_b, u_r = (float(x) for x in (v_top, v_bottom, u_l, u_b, u_r))
    if not all(map(math.isfinite, (v_top, v_bottom, u_l, u_b, u_r))) or not 0.0 <= u_b < W:
        return None
    h = v_bottom - v_top
    if not 4 <= h <= H:
        return None
    r0, r1 = int(round(v_top + 0.3 * h)), int(round(v_top + 0.7 * h)) + 1
    if r0 < 0 or r1 > H:
        return None
    s_l, s_r = min(max(u_b - u_l, 1.0), float(W)), min(max(u_r - u_b, 1.0), float(W))  # (floats: one compilation)
    c0 = int(math.floor(u_b - min(1.75 * s_l + 10.0, reach_px)))
    c1 = int(math.ceil(u_b + min(1.75 * s_r + 10.0, reach_px))) + 1
    c0, c1 = max(c0, 0), min(c1, W)
    if c1 - c0 < 8:
        return None
    fl, fb, fr, w, rms, step = _pair_in(img, tone, r0, r1, c0, c1, u_b, s_l, s_r, PANEL_OVER_SEGMENT)
    if math.isnan(w):  # no blur to speak of: the area method's border stands
        return None
    # L or R beyond the window's reach (or its ramp not wholly inside) is not measured by the fit
    inside = lambda x: c0 + 0.5 * w + 1.0 <= x <= c1 - 1 - 0.5 * w - 1.0  # noqa: E731
    if not c0 <= fb <= c1 - 1:  # B itself must be where the fit saw the band (never off the frame)
        return None
    return (fl if inside(fl) else math.nan), fb, (fr if inside(fr) else math.nan), w, rms, step


@njit(cache=True)
def _silhouette_in(img, tone, rows, c0, c1, sgn, u_b, s, ratio):
    """The silhouette's model on the three bands' mean rows (``rows``: 3 x 2, first and past
    rows) over columns ``c0..c1-1``, mirrored when the panel lies left of B (``sgn`` -1):
    (u_B, the other border or NaN, blur, rms, B's step, the hidden red's width or NaN, the
    bands' colours (:func:`_residual`'s, at the fit)).

    First the silhouette itself (``mode`` 1).  Then its black and white bands' near end is
    fitted apart from the colour's border (``mode`` 2, from the estimates at that blur): where
    they run on more than ``HIDDEN_PANEL_PX`` past it over the background's side, there is more
    marker there, the other panel seen nearly edge-on (its red or blue a strip of a few pixels
    that the coarse search did not segment), and B is fitted with that panel (``mode`` 3)."""
    n = c1 - c0
    ys = np.zeros((3, n, 3))
    for b in range(3):
        prof = band_profile(img, tone, rows[b, 0], rows[b, 1], c0, c1)
        for i in range(n):
            ys[b, i if sgn > 0 else n - 1 - i] = prof[i]
    u = np.empty(n)
    for i in range(n):
        u[i] = (c0 + i) if sgn > 0 else -(c1 - 1 - i)
    ub0 = sgn * u_b
    p, rms, step, colours = _fit(1, u, ys, np.array([ub0, ub0 + s, 1.0]), ratio, 20, True)
    hidden = np.nan
    q, _, _, _ = _fit(2, u, ys, np.array([p[0], p[1], p[0], p[2]]), ratio, 20, False)
    if q[0] - q[2] > HIDDEN_PANEL_PX:
        # started where the run-on says (the bands end at the hidden panel's end, ratio x its red
        # out from B, which lies that far from the bands' end), and a third narrower and wider,
        # at the blur the bands showed and 3 px
        # either side: a start at a fixed red width (3 px) slid into the wrong minimum of two
        # (one clean view: B 5.3 px off, where the truth's was the lower)
        s_run = (q[0] - q[2]) / ratio
        ws, scratch = _workspace(n), np.empty(9 * n)
        best, start = -1.0, np.zeros(4)
        for fs in (0.6, 1.0, 1.5):
            for dw in (-3.0, 0.0, 3.0):
                t = np.array([fs * s_run, q[2] + ratio * fs * s_run, q[1], max(q[3] + dw, 0.5)])
                c, _ = _residual(3, u, ys, t, ratio, scratch, ws)
                if best < 0 or c < best:
                    best, start = c, t
        h3, rms3, step3, colours3 = _fit(3, u, ys, start, ratio, 20, False)
        if _valid(3, h3) and h3[0] >= HIDDEN_RED_MIN_PX:  # (narrower, its pieces only lend the fit freedom at B)
            p[0], p[1], p[2], rms, step, hidden, colours = h3[1], h3[2], h3[3], rms3, step3, h3[0], colours3
    inside = u[0] + 0.5 * p[2] + 1.0 <= p[1] <= u[n - 1] - 0.5 * p[2] - 1.0
    return sgn * p[0], (sgn * p[1] if inside else np.nan), p[2], rms, step, hidden, colours


def blurred_silhouette(img: np.ndarray, tone: np.ndarray, v_top: float, v_bottom: float, u_b: float, u_far: float,
                       reach_px: float = 30.0) -> Optional[tuple[float, float, float, float, float, float, np.ndarray]]:
    """(u_B, u of the panel's other border, blur_px, rms, B's step, the width of the other
    panel's red (blue) seen edge-on beside B, or NaN, and the colours the fit gives the black
    band, the silhouette's colour, the white band and that red (blue; NaN without it): rows
    of a 4 x 3 array, BGR in linear light) of a silhouette whose colour
    band spans rows ``v_top`` to ``v_bottom`` at B, from the estimates ``u_b`` and ``u_far``
    (R for an S1, right of B; L for an S2, left of it; raw pixels).  The other border is NaN
    where its ramp is not inside the window.  None when a band leaves the frame.

    The fit uses the middles of the colour band and of the black and white bands (the spine
    is their edge too, which keeps it against a wall of the segment's colour), and columns
    from ``BACKGROUND_REACH_PX`` on the background's side to the panel's estimated end plus
    10 px (at most ``reach_px``).  An S2 is fitted mirrored."""
    H, W = img.shape[:2]
    v_top, v_bottom, u_b, u_far = (float(x) for x in (v_top, v_bottom, u_b, u_far))
    if not all(map(math.isfinite, (v_top, v_bottom, u_b, u_far))) or not 0.0 <= u_b < W or u_far == u_b:
        return None
    h = v_bottom - v_top
    if not 4 <= h <= H:
        return None
    bands = ((v_top + 0.3 * h, v_top + 0.7 * h), (v_top - 0.6 * h, v_top - 0.2 * h),
             (v_bottom + 0.2 * h, v_bottom + 0.6 * h))
    rows = np.array([(int(round(a)), int(round(b)) + 1) for a, b in bands], np.int64)
    if rows[:, 0].min() < 0 or rows[:, 1].max() > H:
        return None
    sgn = 1.0 if u_far > u_b else -1.0
    s = min(max(sgn * (u_far - u_b), 1.0), float(W))  # (a float: one compilation)
    near, far = BACKGROUND_REACH_PX, min(1.75 * s + 10.0, reach_px)
    c0 = int(math.floor(u_b - (near if sgn > 0 else far)))
    c1 = int(math.ceil(u_b + (far if sgn > 0 else near))) + 1
    c0, c1 = max(c0, 0), min(c1, W)
    if c1 - c0 < 8:
        return None
    out = _silhouette_in(img, tone, rows, c0, c1, sgn, u_b, s, PANEL_OVER_SEGMENT)
    if not c0 <= out[0] <= c1 - 1:  # B itself must be where the fit saw the bands
        return None
    return out

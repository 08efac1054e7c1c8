"""The detector's inner loops, compiled with numba.

At the sizes of one frame (a few hundred profiles of a dozen samples, a
320x240 coarse image) the cost of the numpy versions was the number of calls,
about 150 a frame, not the arithmetic.  Each function here is one call with
plain loops.  The first call compiles (cached on disk next to this file, so
once per install); ``NUMBA_DISABLE_JIT=1`` runs them as plain Python.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def banded_runs(cls, sch, vch, black_k, white_sat_max, white_ratio):
    """The colour classes (1-4) of the pixels whose vertical run has the marker's banding, 0
    elsewhere: the pixel above the run dark (value < ``black_k`` times the run's mid value),
    the pixel below bright (> ``white_ratio`` times it) and grey (saturation <
    ``white_sat_max``).  A run of 3 rows or more is judged one row further out, past its
    anti-aliased ends.  Runs must be at least 2 rows long and end inside the image."""
    H, W = cls.shape
    lab = np.zeros((H, W), np.uint8)
    cur = np.zeros(W, np.uint8)  # class of the open run in each column (0: none)
    beg = np.zeros(W, np.int64)
    for r in range(H + 1):
        for c in range(W):
            v = cls[r, c] if r < H else 0
            if v == cur[c]:
                continue
            u = cur[c]
            if u != 0:  # close the run u in rows beg[c] .. r-1
                s = beg[c]
                ln = r - s
                k = 1 if ln >= 3 else 0
                ra, rb = s - 1 - k, r + k
                if ln >= 2 and ra >= 0 and rb < H:
                    vr = np.float32(vch[(s + r) >> 1, c])
                    if (vch[ra, c] < black_k * vr and sch[rb, c] < white_sat_max
                            and vch[rb, c] > white_ratio * vr):
                        for i in range(s, r):
                            lab[i, c] = u
            cur[c] = v
            beg[c] = r
    return lab


@njit(cache=True)
def _solve(n, st, se, stt, ste, mean, ridge, c0, c1, use):
    """Lines from per-group sums, only for groups with ``use``; with a slope prior (mean,
    ridge) the slope is the MAP estimate."""
    for j in range(n.shape[0]):
        if not use[j]:
            continue
        nn = max(n[j], 1e-12)
        var = stt[j] - st[j] * st[j] / nn + ridge[j]
        cov = ste[j] - st[j] * se[j] / nn + ridge[j] * mean[j]
        if var <= 1e-9:
            var, cov = 1.0, 0.0
        c1[j] = cov / var
        c0[j] = (se[j] - c1[j] * st[j]) / nn


@njit(cache=True)
def fit_lines(t, e, g, n_groups, k, mean, ridge):
    """Least-squares lines e = c0 + c1 t per group label ``g``, one k-sigma refit.

    Non-finite ``e`` are left out.  The rejection scale is taken without the
    group's worst point (with it, one outlier among n points can never stand
    out by more than (n - 1) / sqrt(n) sigma), on n - 3 degrees of freedom;
    groups of 3 points or fewer reject nothing.  Returns (c0, c1, count, rms)
    over the points kept.
    """
    N = t.shape[0]
    n = np.zeros(n_groups)
    st, se, stt, ste = np.zeros(n_groups), np.zeros(n_groups), np.zeros(n_groups), np.zeros(n_groups)
    for i in range(N):
        if np.isfinite(e[i]):
            j = g[i]
            n[j] += 1.0
            st[j] += t[i]
            se[j] += e[i]
            stt[j] += t[i] * t[i]
            ste[j] += t[i] * e[i]
    c0, c1 = np.zeros(n_groups), np.zeros(n_groups)
    _solve(n, st, se, stt, ste, mean, ridge, c0, c1, np.ones(n_groups, np.bool_))
    r = np.zeros(N)
    r2, worst = np.zeros(n_groups), np.zeros(n_groups)
    for i in range(N):
        if np.isfinite(e[i]):
            j = g[i]
            r[i] = e[i] - (c0[j] + c1[j] * t[i])
            q = r[i] * r[i]
            r2[j] += q
            worst[j] = max(worst[j], q)
    lim = np.full(n_groups, np.inf)
    for j in range(n_groups):
        if n[j] >= 4:
            lim[j] = max(k * np.sqrt(max(r2[j] - worst[j], 0.0) / max(n[j] - 3.0, 1.0)), 0.15)
    out = np.zeros(N, np.bool_)
    n2 = n.copy()
    for i in range(N):
        if abs(r[i]) > lim[g[i]]:
            out[i] = True
            n2[g[i]] -= 1.0
    use = (n2 >= 2) & (n2 < n)
    if use.any():
        for j in range(n_groups):
            if use[j]:
                n[j] = st[j] = se[j] = stt[j] = ste[j] = r2[j] = 0.0
        for i in range(N):
            j = g[i]
            if use[j] and np.isfinite(e[i]) and not out[i]:
                n[j] += 1.0
                st[j] += t[i]
                se[j] += e[i]
                stt[j] += t[i] * t[i]
                ste[j] += t[i] * e[i]
        _solve(n, st, se, stt, ste, mean, ridge, c0, c1, use)
        for i in range(N):
            j = g[i]
            if use[j] and np.isfinite(e[i]) and not out[i]:
                q = e[i] - (c0[j] + c1[j] * t[i])
                r2[j] += q * q
    rms = np.sqrt(r2 / np.maximum(n, 1.0))
    return c0, c1, n, rms


@njit(cache=True)
def _edges(img, start, t, g, n_groups, vertical, kn, pooled, sign, wts, min_contrast, e):
    """The area-method edge of every profile, in pixels along it, into ``e`` (NaN: no edge).

    Profile n samples ``kn[n]`` pixels from ``start[n]`` down column ``t[n]`` (``vertical``)
    or along row ``t[n]``, each the pixel's BGR weighted by ``wts[n]``.  The levels either side
    are the means of its first and last two samples, pooled over the profiles of its group
    unless ``pooled`` is False for it.  A profile whose levels differ by less than
    ``min_contrast`` in the direction ``sign`` (+1 rising, -1 falling, 0 either) has no edge."""
    H, W = img.shape[0], img.shape[1]
    N = start.shape[0]
    kmax = kn.max()
    prof = np.zeros((N, kmax))
    a, b = np.empty(N), np.empty(N)
    ga, gb, gn = np.zeros(n_groups), np.zeros(n_groups), np.zeros(n_groups)
    for n in range(N):
        for i in range(kn[n]):
            if vertical[n]:
                rr, cc = min(max(start[n] + i, 0), H - 1), t[n]
            else:
                rr, cc = t[n], min(max(start[n] + i, 0), W - 1)
            prof[n, i] = img[rr, cc, 0] * wts[n, 0] + img[rr, cc, 1] * wts[n, 1] + img[rr, cc, 2] * wts[n, 2]
        a[n] = prof[n, 0] + prof[n, 1]
        b[n] = prof[n, kn[n] - 2] + prof[n, kn[n] - 1]
        ga[g[n]] += a[n]
        gb[g[n]] += b[n]
        gn[g[n]] += 1.0
    for n in range(N):
        if pooled[n]:
            a[n], b[n] = ga[g[n]] / gn[g[n]], gb[g[n]] / gn[g[n]]
        lo, hi = 0.5 * a[n], 0.5 * b[n]
        d = hi - lo
        if (abs(d) if sign[n] == 0 else d * sign[n]) < min_contrast[n]:
            e[n] = np.nan
            continue
        s = 0.0
        for i in range(kn[n]):
            s += min(max((prof[n, i] - lo) / d, 0.0), 1.0)
        e[n] = start[n] + kn[n] - 0.5 - s


@njit(cache=True)
def refine_profiles(img, start, t, g, n_groups, vertical, kn, half, pooled, sign, wts, min_contrast,
                    role, is_border, border_mid, border_r, mean, ridge, k):
    """Edges and grouped line fits of one frame's profiles, in up to two passes.

    ``role`` per profile: 0 ordinary, 1 a silhouette border's colour-band row, 2 its black
    band row, 3 its white band row.  A silhouette's band rows count only when their median edge is within
    0.5 px of the colour rows'.  After the first pass, windows found off-centre are moved
    (a border group whose line at ``border_mid`` is far from its window's centre for its
    half-width ``border_r``; a band profile whose edge is so near an end that a plateau
    sample may be mixed) and everything is run once more.  ``start`` is updated in place.
    Returns per group (c0, c1, count, rms) and, (n_groups, 3), a silhouette border's rows with
    an edge in the colour band and, where they agree with it, in the black and white bands.
    """
    H, W = img.shape[0], img.shape[1]
    N = start.shape[0]
    first = np.full(n_groups, -1, np.int64)
    for n in range(N):
        if first[g[n]] < 0:
            first[g[n]] = n
    e = np.empty(N)
    rows = np.zeros((n_groups, 3), np.int64)  # per group: colour, black and white rows with an edge
    tf = t.astype(np.float64)
    c0 = c1 = cnt = rms = np.zeros(0)
    for it in range(2):
        _edges(img, start, t, g, n_groups, vertical, kn, pooled, sign, wts, min_contrast, e)
        for j in range(n_groups):  # silhouettes: band rows must agree with the colour rows
            if not is_border[j] or first[j] < 0:
                continue
            ec, eb = [], []
            for n in range(first[j], N):
                if g[n] != j:
                    break
                if role[n] == 1 and np.isfinite(e[n]):
                    ec.append(e[n])
                elif role[n] >= 2 and np.isfinite(e[n]):
                    eb.append(e[n])
            rows[j, :] = 0
            rows[j, 0] = len(ec)
            if len(ec) >= 2 and len(eb) > 0 and abs(np.median(np.array(ec)) - np.median(np.array(eb))) > 0.5:
                for n in range(first[j], N):
                    if g[n] != j:
                        break
                    if role[n] >= 2:
                        e[n] = np.nan
            else:
                for n in range(first[j], N):
                    if g[n] != j:
                        break
                    if role[n] >= 2 and np.isfinite(e[n]):
                        rows[j, role[n] - 1] += 1
        c0, c1, cnt, rms = fit_lines(tf, e, g, n_groups, k, mean, ridge)
        if it == 1:
            break
        moved = False
        for j in range(n_groups):
            if not is_border[j] or cnt[j] < 1:
                continue
            rj = border_r[j]
            u_new = c0[j] + c1[j] * border_mid[j]
            cu = int(np.rint(u_new)) - rj
            centre = start[first[j]] + rj
            if abs(u_new - centre) >= max(0.75, rj - 2.5) and 0 <= cu <= W - (2 * rj + 1):
                for n in range(first[j], N):
                    if g[n] != j:
                        break
                    start[n] = cu
                moved = True
        for n in range(N):
            if vertical[n] and np.isfinite(e[n]):
                off = int(np.rint(e[n] - (start[n] + half[n])))
                if abs(off) > max(half[n] - 3, 0):
                    start[n] = min(max(start[n] + off, 0), H - kn[n])
                    moved = True
        if not moved:
            break
    return c0, c1, cnt, rms, rows


_warm = False


def warm_up() -> None:
    """Load (or compile) every kernel for the argument types the detector passes, once per
    process: the first call of a numba function costs ~0.5 s even from the disk cache, which
    must not land in the first cycle of a control loop."""
    global _warm
    if _warm:
        return
    u8 = np.zeros((8, 8), np.uint8)
    banded_runs(u8, u8, u8, 0.75, 90.0, 0.7)
    i64, f64, yes = np.zeros(2, np.int64), np.zeros(2), np.ones(2, np.bool_)
    one = np.ones(1, np.bool_)
    refine_profiles(np.zeros((8, 8, 3), np.uint8), i64.copy(), i64, i64, 1, yes, np.full(2, 5, np.int64),
                    np.full(2, 2, np.int64), yes, f64, np.zeros((2, 3)), np.ones(2), i64, one, np.zeros(1),
                    np.zeros(1, np.int64), np.zeros(1), np.zeros(1), 3.0)
    fit_lines(f64, f64, i64, 1, 3.0, np.zeros(1), np.zeros(1))
    _warm = True

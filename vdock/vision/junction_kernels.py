"""The junction refinement's bookkeeping, compiled: where each profile goes, and the fits
assembled into junctions (:class:`vdock.vision.junctions.JunctionRefiner`).

A frame has one to three junction jobs; placing their few dozen profiles and turning the
fitted lines back into junctions were a few hundred small Python operations each, more
time than locating and fitting the edges (:func:`vdock.vision.kernels.refine_profiles`).
The rules are the ones :mod:`vdock.vision.junctions` documents; the arrays they work on:

* ``segs`` (jobs x 2 x 7): per job its left and right segment as present (0/1), left
  edge (``x - 0.5``), width, top_l, top_r, bot_l, bot_r;
* ``code`` per job: the colour pair's row in the pair tables (``PAIRS`` in junctions).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from vdock.vision.kernels import refine_profiles

MAX_PROFILES_PER_JOB = 72  # 12 colour rows + 2 x 6 band rows (border), 2 sides x 2 edges x 12 columns
# band-edge columns per side and edge at most: their noise averages out in the edge's line (the
# real-light dl median, seeds 0-2: 6 columns 1.09 %, 12 0.93 %, 24 0.97 %)
BAND_COLUMNS = 12
MAX_GROUPS_PER_JOB = 5  # the border, and the top and bottom edge on each side


@njit(cache=True)
def _rint(x):
    """Python's round() of a float: to the nearest integer, halves to even."""
    return int(np.rint(x))


@njit(cache=True)
def _plan(segs, code, need_bottom, H, W, r_cfg, ramp_max_px, border_w, border_sign, side_w, side_bg):
    """Every profile of the frame's jobs: per profile its window start, fixed coordinate, group
    and role (1-3 a silhouette border's colour, black and white band rows, else 0); per group its
    job, kind (-1 the border, 0 the top and 1 the bottom band edge), the v at which a band group
    takes the border's u, the segment's width, and its table row (down a column, window, half,
    rowwise, sign, 3 weights); per job whether it has a border window, the coarse border's u,
    its mid-row and band height, and the border window's half-width and widest half-width.

    ``side_w`` (pairs x 2 sides x 2 edges x 3): the band edges' channel weights of each side's
    colour; ``side_bg`` (pairs x 2): the side is a silhouette's background."""
    J = segs.shape[0]
    start = np.empty(J * MAX_PROFILES_PER_JOB, np.int64)
    tt = np.empty(J * MAX_PROFILES_PER_JOB, np.int64)
    grp = np.empty(J * MAX_PROFILES_PER_JOB, np.int64)
    role = np.zeros(J * MAX_PROFILES_PER_JOB, np.int64)
    gjob = np.empty(J * MAX_GROUPS_PER_JOB, np.int64)
    gkind = np.empty(J * MAX_GROUPS_PER_JOB, np.int64)
    gvb = np.zeros(J * MAX_GROUPS_PER_JOB)
    gsw = np.zeros(J * MAX_GROUPS_PER_JOB)
    gtab = np.zeros((J * MAX_GROUPS_PER_JOB, 8))
    ok = np.zeros(J, np.bool_)
    ju, jmid, jh = np.zeros(J), np.zeros(J), np.zeros(J)
    jr, jrmax = np.zeros(J, np.int64), np.zeros(J, np.int64)
    n = 0
    ng = 0
    rows = np.empty(24, np.int64)
    roles = np.empty(24, np.int64)
    for j in range(J):
        hl, hr = segs[j, 0, 0] > 0, segs[j, 1, 0] > 0
        L, R = segs[j, 0], segs[j, 1]
        l_right, r_left = L[1] + L[2], R[1]  # Segment.right, Segment.left
        if hl and hr:
            u0 = 0.5 * (l_right + r_left)
            top0, bot0 = 0.5 * (L[4] + R[3]), 0.5 * (L[6] + R[5])
        elif hl:
            u0, top0, bot0 = l_right, L[4], L[6]
        else:
            u0, top0, bot0 = r_left, R[3], R[5]
        h = bot0 - top0
        if h < 3:
            continue
        wmin = min(L[2], R[2]) if hl and hr else (L[2] if hl else R[2])
        r = int(max(2.0, min(float(r_cfg), math.floor(wmin / 2.0) - 1.0)))
        if hl and hr:  # a gap (a blurred spine): the window spans it
            r = max(r, min(int(math.ceil(0.5 * (r_left - l_right))) + 2, r_cfg + int(math.floor(h / 2.0))))
        nrow = min(12, max(2, int(0.4 * h)))
        step = (0.4 * h) / (nrow - 1)
        m = 0
        for i in range(nrow):
            rows[m] = _rint(top0 + 0.3 * h + step * i)
            roles[m] = 1
            m += 1
        sil = side_bg[code[j], 0] or side_bg[code[j], 1]
        if sil:
            nb = min(6, max(1, int(0.3 * h)))
            for band in range(2):
                for i in range(nb):
                    x = i / (nb - 1) if nb > 1 else 0.0
                    rows[m] = _rint(top0 - 0.6 * h + 0.4 * h * x) if band == 0 else _rint(bot0 + 0.2 * h + 0.4 * h * x)
                    roles[m] = 2 + band
                    m += 1
        kept = 0
        for i in range(m):
            if 0 <= rows[i] < H:
                kept += 1
        if kept < 2:
            continue
        # a strip of 2 px on one side: the window is centred on the other side's pixel
        narrow_r = hr and R[2] < 4 and (not hl or L[2] >= 4)
        narrow_l = hl and L[2] < 4 and (not hr or R[2] >= 4)
        centre = math.floor(u0) if narrow_r else (math.ceil(u0) if narrow_l else _rint(u0))
        c0 = int(centre) - r
        if c0 < 0 or c0 + 2 * r + 1 > W:
            continue
        ok[j] = True
        ju[j], jmid[j], jh[j], jr[j] = u0, 0.5 * (top0 + bot0), h, r
        jrmax[j] = max(r, min(ramp_max_px, int(wmin) - 3))
        gjob[ng], gkind[ng] = j, -1
        gtab[ng, 0], gtab[ng, 1], gtab[ng, 2] = 0.0, 2 * r + 1, r
        gtab[ng, 3], gtab[ng, 4] = 1.0 if sil else 0.0, border_sign[code[j]]
        gtab[ng, 5], gtab[ng, 6], gtab[ng, 7] = border_w[code[j], 0], border_w[code[j], 1], border_w[code[j], 2]
        for i in range(m):
            if 0 <= rows[i] < H:
                start[n], tt[n], grp[n] = c0, rows[i], ng
                role[n] = roles[i] if sil else 0
                n += 1
        ng += 1
        # the band edges: columns near the border on each side with a known colour
        rv = int(max(2.0, min(float(r_cfg), 0.35 * h)))
        K = 2 * rv + 1
        for side in range(2):
            if not (hl if side == 0 else hr) or side_bg[code[j], side]:
                continue
            S = segs[j, side]
            span = S[2]
            ncol = int(max(1.0, min(float(BAND_COLUMNS), span - 3.0)))
            stp = max(1.0, (span - 3.0) / ncol)
            sgn = -1.0 if side == 0 else 1.0
            s_left, den = S[1], max(1.0, S[2] - 1.0)
            first = min(2.0, 0.5 * span)  # a strip of 2 px (a panel seen edge-on): its middle
            for gi in range(2 if need_bottom[j] else 1):
                a, b = (S[3], S[4]) if gi == 0 else (S[5], S[6])
                n0 = n
                for i in range(ncol):
                    c = _rint(u0 + sgn * (first + i * stp))
                    t = min(max((c - s_left) / den, 0.0), 1.0)
                    r0 = _rint(a + (b - a) * t) - rv
                    if 0 <= c < W and r0 >= 0 and r0 + K <= H:
                        start[n], tt[n], grp[n] = r0, c, ng
                        n += 1
                if n > n0:
                    gjob[ng], gkind[ng] = j, gi
                    gvb[ng], gsw[ng] = (b if side == 0 else a), span
                    gtab[ng, 0], gtab[ng, 1], gtab[ng, 2], gtab[ng, 3], gtab[ng, 4] = 1.0, K, rv, 1.0, 1.0
                    for c3 in range(3):
                        gtab[ng, 5 + c3] = side_w[code[j], side, gi, c3]
                    ng += 1
    return (start[:n], tt[:n], grp[:n], role[:n], gjob[:ng], gkind[:ng], gvb[:ng], gsw[:ng], gtab[:ng],
            ok, ju, jmid, jh, jr, jrmax)


CLEAR_MIN_COLUMNS = 4  # a band edge's fit over this many columns or more can outvote another side's
CLEAR_RMS_RATIO = 0.5  # ... when its rms is at most this share of the other's


@njit(cache=True)
def _agree(vals, ws, rs, ns, k, tol, wide_px, clear):
    """The mean of the band-edge rows ``vals[:k]`` of a junction's sides if they agree (within
    ``tol``), else of the sides whose segment is at least ``wide_px`` wide (some narrower).
    When all are wide and disagree: with ``clear``, the side whose edge fits best (its rms
    ``rs``), over ``CLEAR_MIN_COLUMNS`` columns (``ns``) or more and at most ``CLEAR_RMS_RATIO``
    of the rms of any other such side; NaN otherwise.  (A pair's bottom edge under glare: the
    highlight on one panel washes the lower part of its colour into the white band, whose edge
    then lies 20 px up and fits worse; its B was lost.)"""
    lo, hi = vals[0], vals[0]
    for i in range(1, k):
        lo, hi = min(lo, vals[i]), max(hi, vals[i])
    if hi - lo <= tol:
        s = 0.0
        for i in range(k):
            s += vals[i]
        return s / k
    s, c = 0.0, 0
    for i in range(k):
        if ws[i] >= wide_px:
            s += vals[i]
            c += 1
    if c == k:
        if not clear:
            return np.nan
        best = -1
        for i in range(k):
            if ns[i] >= CLEAR_MIN_COLUMNS and (best < 0 or rs[i] < rs[best]):
                best = i
        if best < 0:
            return np.nan
        for i in range(k):
            if i != best and ns[i] >= CLEAR_MIN_COLUMNS and rs[best] > CLEAR_RMS_RATIO * rs[i]:
                return np.nan
        return vals[best]
    if c == 0:
        s = 0.0
        for i in range(k):
            s += vals[i]
        return s / k
    return s / c


@njit(cache=True)
def assemble_fits(gjob, gkind, gvb, gsw, fa, fb, cnt, rms, nrows, ok, need_bottom, jmid, jh, max_rms_px):
    """Per job (rows of the result): found (0/1), u, v, v_bottom, u_bottom, rms, and a
    silhouette border's colour, black and white rows.  The junction is where the border line
    meets the top edge (each side's band line evaluated at the border, one fixed-point step),
    dl its length to the bottom edge; a job without a border line, a top edge (or, for B, a
    bottom edge), or with sides that disagree (for the bottom edge, unless one fits clearly best:
    _agree), is not found."""
    J = ok.shape[0]
    ng = gjob.shape[0]
    out = np.zeros((J, 9))
    for j in range(J):
        if not ok[j]:
            continue
        bk = -1
        for k in range(ng):
            if gjob[k] == j and gkind[k] == -1:
                bk = k
                break
        if bk < 0 or cnt[bk] < 1 or rms[bk] > max_rms_px:
            continue
        a_u, b_u = fa[bk], fb[bk]
        tops, tws, trs, tns = np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2)
        bots, bws, brs, bns = np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2)
        nt = nb = 0
        for k in range(ng):
            if gjob[k] != j or gkind[k] < 0 or cnt[k] < 1:
                continue
            ub = a_u + b_u * gvb[k]
            v = fa[k] + fb[k] * ub
            v = fa[k] + fb[k] * (a_u + b_u * v)  # one fixed-point step onto the border
            if gkind[k] == 0 and nt < 2:
                tops[nt], tws[nt], trs[nt], tns[nt] = v, gsw[k], rms[k], cnt[k]
                nt += 1
            elif gkind[k] == 1 and nb < 2:
                bots[nb], bws[nb], brs[nb], bns[nb] = v, gsw[k], rms[k], cnt[k]
                nb += 1
        if nt == 0 or (need_bottom[j] and nb == 0):
            continue
        tol = max(2.5, 0.2 * jh[j])
        v_top = _agree(tops, tws, trs, tns, nt, tol, 6.0, False)
        if np.isnan(v_top):
            continue
        if need_bottom[j]:
            v_bot = _agree(bots, bws, brs, bns, nb, tol, 6.0, True)
            if np.isnan(v_bot):
                continue
        else:
            v_bot = jmid[j] + 0.5 * jh[j]  # L and R: only the junction is a feature
        if v_bot - v_top < 2:
            continue
        out[j, 0] = 1.0
        out[j, 1], out[j, 2], out[j, 3], out[j, 4] = a_u + b_u * v_top, v_top, v_bot, a_u + b_u * v_bot
        out[j, 5] = rms[bk]
        out[j, 6], out[j, 7], out[j, 8] = nrows[bk, 0], nrows[bk, 1], nrows[bk, 2]
    return out


@njit(cache=True)
def plan_profiles(segs, code, need_bottom, H, W, r_cfg, ramp_max_px, border_w, border_sign, side_w, side_bg,
                  ridge, strip_max_px):
    """:func:`_plan`, expanded to what :func:`vdock.vision.kernels.refine_profiles` takes.

    Per profile: start, t, group, role, down a column, window length, half-width, pooled (a
    pair's border rows share their levels), sign, weights (a silhouette's black and white band
    rows: luminance, either way), minimum contrast.  Per group: job, kind, v for the border's u,
    segment width, is a border, mid-row, half-width, widest half-width, peer (a silhouette's
    border widens only as far as a border of two marker colours in the frame does: the frame's
    motion blur is one, and its background may hold an edge of its own just past the border,
    which with it looks like one wide ramp), slope prior's ridge, and the side of a silhouette's
    strip (``toward``, see :func:`vdock.vision.kernels.refine_profiles`).  Per job: found a window,
    the coarse border's u, mid-row, band height."""
    (start, t, g, role, gjob, gkind, gvb, gsw, gtab, ok, ju, jmid, jh, jr, jrmax) = _plan(
        segs, code, need_bottom, H, W, r_cfg, ramp_max_px, border_w, border_sign, side_w, side_bg)
    N, ng = start.shape[0], gjob.shape[0]
    vertical = np.empty(N, np.bool_)
    kn, half = np.empty(N, np.int64), np.empty(N, np.int64)
    pooled = np.empty(N, np.bool_)
    sg, wts, min_contrast = np.empty(N), np.empty((N, 3)), np.empty(N)
    for n in range(N):
        row = gtab[g[n]]
        vertical[n] = row[0] > 0
        kn[n], half[n] = int(row[1]), int(row[2])
        pooled[n] = row[3] <= 0
        min_contrast[n] = 8.0 if vertical[n] else 20.0
        if role[n] >= 2:
            sg[n] = 0.0
            wts[n, 0] = wts[n, 1] = wts[n, 2] = 1.0
        else:
            sg[n] = row[4]
            wts[n, 0], wts[n, 1], wts[n, 2] = row[5], row[6], row[7]
    is_border = gkind < 0
    # a silhouette's strip (a panel seen edge-on, up to strip_max_px wide) right of its border
    # (+1, S1) or left of it (-1, S2)
    toward = np.zeros(ng, np.int64)
    for k in range(ng):
        j = gjob[k]
        if is_border[k]:
            if side_bg[code[j], 0] and segs[j, 1, 0] > 0 and segs[j, 1, 2] <= strip_max_px:
                toward[k] = 1
            elif side_bg[code[j], 1] and segs[j, 0, 0] > 0 and segs[j, 0, 2] <= strip_max_px:
                toward[k] = -1
    mid, ridges = np.zeros(ng), np.zeros(ng)
    rad, rmax = np.zeros(ng, np.int64), np.zeros(ng, np.int64)
    peer = np.full(ng, -1, np.int64)
    marker = -1
    for k in range(ng):
        if is_border[k] and not (side_bg[code[gjob[k]], 0] or side_bg[code[gjob[k]], 1]):
            marker = k
            break
    for k in range(ng):
        if is_border[k]:
            j = gjob[k]
            mid[k], rad[k], rmax[k], ridges[k] = jmid[j], jr[j], jrmax[j], ridge
            if side_bg[code[j], 0] or side_bg[code[j], 1]:
                peer[k] = marker
    return (start, t, g, role, vertical, kn, half, pooled, sg, wts, min_contrast,
            gjob, gkind, gvb, gsw, is_border, mid, rad, rmax, peer, ridges, ok, ju, jmid, jh, toward)


@njit(cache=True)
def refine_jobs(img, segs, code, need_bottom, r_cfg, ramp_max_px, border_w, border_sign, side_w, side_bg, ridge,
                strip_max_px, max_rms_px, tone):
    """:func:`plan_profiles`, :func:`vdock.vision.kernels.refine_profiles` and
    :func:`assemble_fits` in one call, for a camera without lens distortion (the border's slope
    prior is then 0): the plan's 26 arrays never go out to Python and back (their boxing and
    two more calls were a quarter of a refinement's time)."""
    H, W = img.shape[0], img.shape[1]
    (start, ti, g, role, vertical, kn, half, pooled, sg, wts, min_contrast, gjob, gkind, gvb, gsw, is_border, mid,
     rad, rmax, peer, ridge_g, ok, ju, jmid, jh, toward) = plan_profiles(
        segs, code, need_bottom, H, W, r_cfg, ramp_max_px, border_w, border_sign, side_w, side_bg, ridge,
        strip_max_px)
    if gjob.shape[0] == 0:
        return np.zeros((segs.shape[0], 9))
    mean = np.zeros(gjob.shape[0])
    fa, fb, cnt, rms, nrows = refine_profiles(
        img, start, ti, g, gjob.shape[0], vertical, kn, half, pooled, sg, wts, min_contrast, role, is_border, mid,
        rad, rmax, peer, mean, ridge_g, 3.0, max_rms_px, tone, toward)
    return assemble_fits(gjob, gkind, gvb, gsw, fa, fb, cnt, rms, nrows, ok, need_bottom, jmid, jh, max_rms_px)

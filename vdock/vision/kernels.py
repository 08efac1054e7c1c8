"""The detector's inner loops, compiled with numba.

At the sizes of one frame (a few hundred profiles of a dozen samples, a
320x240 coarse image) the cost of the numpy versions was the number of calls,
about 150 a frame, not the arithmetic.  Each function here is one call with
plain loops.  The first call compiles (cached on disk next to this file, so
once per install); ``NUMBA_DISABLE_JIT=1`` runs them as plain Python.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numba import njit


@njit(cache=True)
def hue_class(b, g, r, lut, sat_min):
    """Colour class (1-4, 0 none) of a BGR triple by its hue (``lut``: class of each OpenCV hue
    0-180), or 0 when its saturation (max - min) / max is below ``sat_min`` (0..1)."""
    h, sat = hue_sat(b, g, r)
    if sat <= 0 or sat < sat_min:
        return 0
    return lut[int(h * 0.5 + 0.5) % 180]


@njit(cache=True)
def hue_sat(b, g, r):
    """HSV hue (degrees) and saturation (0..1) of a BGR triple."""
    mx = max(b, max(g, r))
    mn = min(b, min(g, r))
    c = mx - mn
    if mx <= 0 or c <= 0:
        return 0.0, 0.0
    if mx == r:
        h = 60.0 * (g - b) / c
        if h < 0:
            h += 360.0
    elif mx == g:
        h = 60.0 * (b - r) / c + 120.0
    else:
        h = 60.0 * (r - g) / c + 240.0
    return h, c / mx


@njit(cache=True)
def lit_paper(w, sat_max, cast_sat_max):
    """Can ``w`` (BGR) be white paper under some light?  Grey (saturation up to ``sat_max``), or
    tinted along the light's own colours, the blackbody locus: warm (hue 10-60 deg, a tungsten
    lamp that the camera balances only partly) or cool (190-240 deg, daylight through a camera
    set for a lamp), up to ``cast_sat_max``.  A light never turns paper green, magenta or cyan,
    a painted wall may."""
    h, sat = hue_sat(w[0], w[1], w[2])
    if sat <= sat_max:
        return True
    return sat <= cast_sat_max and ((10.0 <= h <= 60.0) or (190.0 <= h <= 240.0))


@njit(cache=True)
def band_class(k, c, w, lut, black_k, black_white_k, white_k, sat_min, white_sat_max, white_cast_sat_max,
               black_sat_max=0.6):
    """The marker's colour model: the class of colour ``c`` (BGR) between the black band ``k``
    above and the white band ``w`` below it, or 0 when they are not the marker's banding.

    Relations only, no absolute level: a print's inks never reflect more than its paper in any
    channel, and its black less than every ink's brightest channel; so the white band is at
    least ``white_k`` times the colour in every channel (and brighter overall), the black band's
    brightest channel below ``black_k`` times the colour's and its sum below ``black_white_k``
    times the white's, and it is a grey (saturation up to ``black_sat_max`` above a few levels of
    noise); and the white must be paper under some light (:func:`lit_paper`).  The colour is then classified after the two-point normalisation
    (c - k) / (w - k) per channel, which removes the light's colour and level (a camera's
    partial white balance, exposure, shade) and the print's paper tint and black level."""
    kmx = max(k[0], max(k[1], k[2]))
    cmx = max(c[0], max(c[1], c[2]))
    if kmx >= black_k * cmx or (k[0] + k[1] + k[2]) >= black_white_k * (w[0] + w[1] + w[2]):
        return 0
    if kmx - min(k[0], min(k[1], k[2])) > black_sat_max * kmx + 4.0:  # black ink: a grey, tinted at most
        return 0
    if w[0] + w[1] + w[2] < 1.08 * (c[0] + c[1] + c[2]) or not lit_paper(w, white_sat_max, white_cast_sat_max):
        return 0
    for i in range(3):
        if w[i] < white_k * c[i]:
            return 0
    n0 = (c[0] - k[0]) / max(w[0] - k[0], 1.0)
    n1 = (c[1] - k[1]) / max(w[1] - k[1], 1.0)
    n2 = (c[2] - k[2]) / max(w[2] - k[2], 1.0)
    if max(n0, max(n1, n2)) < 0.15:
        return 0
    return hue_class(max(n0, 0.0), max(n1, 0.0), max(n2, 0.0), lut, sat_min)


SHADE_RUN_MIN = 6  # interior rows a run needs before a shade across it is looked for
SHADE_MIN = 0.08  # the smallest change of light between the run's ends taken as a shade's edge
SHADE_MIN_LEVELS = 15.0  # ... and in levels, summed over the channels: above a dim ink's noise


@njit(cache=True)
def _ends_differ(mx, mn, col, i0, i1):
    """A cheap first look for :func:`_across_a_shade`: do the brightest plus darkest channels of
    the run's first two interior rows and its last two differ by half ``SHADE_MIN`` or more?"""
    a = float(mx[i0, col]) + float(mx[i0 + 1, col]) + float(mn[i0, col]) + float(mn[i0 + 1, col])
    b = float(mx[i1 - 1, col]) + float(mx[i1 - 2, col]) + float(mn[i1 - 1, col]) + float(mn[i1 - 2, col])
    return abs(a - b) >= 0.5 * SHADE_MIN * max(a, b)


@njit(cache=True)
def _across_a_shade(bgr, col, i0, i1, kk, ww, cc, lut, black_k, black_white_k, white_k, sat_min, white_sat_max,
                    white_cast_sat_max):
    """:func:`band_class` of a run (interior rows i0:i1 of column ``col``) under a shade's edge
    that crosses its colour band: the light there falls (or rises) by one factor in all
    channels from the band's top to its bottom, so the white below is in the light of the run's
    last rows and the black above in that of its first.  The colour is its top third, the white
    taken back to that light by the ratio of the bottom third's brightness to the top third's
    (from ``SHADE_MIN``, and ``SHADE_MIN_LEVELS`` above a dim ink's noise, up to the run's own
    limit, its factor ``jump``).  ``ww`` and ``cc``
    become what was judged.  (Real light: a soft shadow across the lower half of a red panel
    left its white band darker in red than the lit red above, and the panel unfound.)"""
    q = max(2, (i1 - i0) // 3)
    top, bot = np.zeros(3), np.zeros(3)
    for i in range(q):
        for ch in range(3):
            top[ch] += bgr[i0 + i, col, ch]
            bot[ch] += bgr[i1 - 1 - i, col, ch]
    st, sb = top[0] + top[1] + top[2], bot[0] + bot[1] + bot[2]
    if st <= 0.0 or sb <= 0.0 or abs(sb - st) < max(SHADE_MIN * st, SHADE_MIN_LEVELS * q):
        return 0
    rho = sb / st
    for ch in range(3):
        top[ch] /= q
        ww[ch] /= rho
    cid = band_class(kk, top, ww, lut, black_k, black_white_k, white_k, sat_min, white_sat_max,
                     white_cast_sat_max, 0.6)
    if cid:
        for ch in range(3):
            cc[ch] = top[ch]
    return cid


SMALL_PX = 16384  # coarse images up to this size take their extremes in one compiled call
_ONES = np.uint64(0x0101010101010101)  # eight run codes of 1 (the run goes on), read as one word


@njit(cache=True)
def _extremes(bgr):
    """Each pixel's brightest and darkest channel of ``bgr``."""
    h, w = bgr.shape[0], bgr.shape[1]
    mx, mn = np.empty((h, w), np.uint8), np.empty((h, w), np.uint8)
    for y in range(h):
        for x in range(w):
            b, g, r = bgr[y, x, 0], bgr[y, x, 1], bgr[y, x, 2]
            mx[y, x] = max(b, max(g, r))
            mn[y, x] = min(b, min(g, r))
    return mx, mn


def banded_runs(bgr, lut, chroma_min, jump, black_k, black_white_k, white_k, sat_min, white_sat_max,
                white_cast_sat_max):
    """The colour classes (1-4) of the pixels of ``bgr`` (uint8 BGR) whose vertical run has the
    marker's banding, 0 elsewhere; with, at those pixels, the black (``kref``) and white
    (``wref``) references the run was judged against.

    A run is a vertical stretch of chromatic pixels (max - min channel >= ``chroma_min``) whose
    brightest and darkest channels and chroma stay within a factor ``jump`` of the run's mean
    (:func:`_run_codes`): black ink, the colour and a tinted white split there even when the
    light makes all three chromatic.  Each run is then judged by :func:`_judge_runs`.  Each
    pixel's brightest and darkest channel are taken first, by OpenCV on a frame, in one compiled
    call on a tracked window (OpenCV's seven calls cost more than the work there)."""
    bgr = np.ascontiguousarray(bgr)
    if bgr.shape[0] == 0 or bgr.shape[1] == 0:  # nothing to walk (OpenCV has no planes of it)
        mx = mn = np.zeros(bgr.shape[:2], np.uint8)
    elif bgr.shape[0] * bgr.shape[1] <= SMALL_PX:
        mx, mn = _extremes(bgr)
    else:
        b, g, r = cv2.split(bgr)
        mx = cv2.max(b, cv2.max(g, r))
        mn = cv2.min(b, cv2.min(g, r))
    codes = _run_codes(mx, mn, chroma_min, jump, 2.0 * chroma_min)
    return _judge_runs(bgr, mx, mn, codes, lut, black_k, black_white_k, white_k, sat_min, white_sat_max,
                       white_cast_sat_max)


@njit(cache=True)
def _run_codes(mx, mn, chroma_min, jump, slack):
    """Each pixel's place in its column's run: 0 not in a run (grey), 1 the run above goes on
    through it, 2 a run starts at it; ``mx`` and ``mn`` are each pixel's brightest and darkest
    channel.  Rows padded to a multiple of 8 columns with 1.

    A pixel ends the run above it when it is grey or when its brightest or darkest channel, or
    its chroma (mx - mn), has left the run's mean by a factor ``jump``, plus ``slack`` levels of
    noise on the small darkest channel of a saturated colour (a quarter of it on the brightest):
    the chroma splits a tinted black ink from a dark, faded ink of about its brightness.  Tested
    multiplied through by the run's length n, no division.

    Row by row, all columns at once with no branch, so that the compiler runs eight columns in
    one instruction: each column's run sums are the state, carried down.  In float32, whose sums
    of levels are exact up to 2^24 (65,000 rows) and whose products round at 2^-24: the column
    walk in float64 this replaced (2.3x slower) gave the same runs in all but 2 of 15 million
    pixels of 200 real-light frames, and the same classes in all."""
    H, W = mx.shape
    smx = np.zeros(W, np.float32)
    smn = np.zeros(W, np.float32)
    cnt = np.zeros(W, np.float32)
    codes = np.ones((H, (W + 7) // 8 * 8), np.uint8)
    jump = np.float32(jump)
    slack = np.float32(slack)
    slack4 = np.float32(0.25) * slack
    cmin = np.float32(chroma_min)
    one = np.float32(1.0)
    zero = np.float32(0.0)
    for r in range(H):
        mxr = mx[r]
        mnr = mn[r]
        cr = codes[r]
        for c in range(W):
            a = np.float32(mxr[c])
            b = np.float32(mnr[c])
            n = cnt[c]
            sa = smx[c]
            sb = smn[c]
            ch = a - b
            sch = sa - sb
            differs = ((n * a > jump * sa + slack4 * n) | (sa > n * (jump * a + slack4))
                       | (n * b > jump * sb + slack * n) | (sb > n * (jump * b + slack))
                       | (n * ch > jump * sch + slack * n) | (sch > n * (jump * ch + slack)))
            chromatic = ch >= cmin
            on = chromatic & (n > zero) & (~differs)
            smx[c] = sa + a if on else a
            smn[c] = sb + b if on else b
            cnt[c] = n + one if on else (one if chromatic else zero)
            cr[c] = 1 if on else (2 if chromatic else 0)
    return codes


@njit(cache=True)
def _judge_runs(bgr, mx, mn, codes, lut, black_k, black_white_k, white_k, sat_min, white_sat_max,
                white_cast_sat_max):
    """The classes and references of :func:`banded_runs` from the run codes of
    :func:`_run_codes`.  A run of 2 rows or more, ending inside the image, is judged by
    :func:`band_class` on its interior mean, the pixel above it and the pixel below it (one row
    further out for runs of 3 rows or more, past their anti-aliased ends); failing that, a run
    of ``SHADE_RUN_MIN`` interior rows or more whose black is darker than it and whose ends
    differ in light is judged as under a shade's edge (:func:`_across_a_shade`).

    Row by row, in step with the codes: a run is judged at the row that ends it, so a column's
    runs in order from the top (a run's anti-aliased end row taken into the band may relabel the
    run before it), and its channel sums are each column's running sums now less those at the
    run's start (exact, in integers)."""
    H, W = bgr.shape[0], bgr.shape[1]
    lab = np.zeros((H, W), np.uint8)
    kref = np.zeros((H, W, 3), np.uint8)
    wref = np.zeros((H, W, 3), np.uint8)
    kk = np.zeros(3)
    ww = np.zeros(3)
    cc = np.zeros(3)
    start = np.full(W, -1, np.int64)  # the row each column's run started at, -1 none
    words = codes.view(np.uint64)
    flat = bgr.reshape(H, 3 * W)
    acc = np.zeros(3 * W, np.int32)  # each column's channel sums over the rows above r
    at_start = np.zeros(3 * W, np.int32)  # ... over the rows above its run's start
    for r in range(H):
        cr = codes[r]
        wr = words[r]
        for q in range(wr.shape[0]):
            if wr[q] == _ONES:  # eight columns whose runs all go on
                continue
            for col in range(8 * q, min(8 * q + 8, W)):
                code = cr[col]
                if code == 1:
                    continue
                s = start[col]
                j = 3 * col
                s0, s1, s2 = at_start[j], at_start[j + 1], at_start[j + 2]
                if code == 2:
                    start[col] = r
                    at_start[j], at_start[j + 1], at_start[j + 2] = acc[j], acc[j + 1], acc[j + 2]
                else:
                    start[col] = -1
                e = r
                if s < 0 or e - s < 2:
                    continue
                k = 1 if e - s >= 3 else 0
                ra, rb = s - 1 - k, e + k
                if ra < 0 or rb >= H:
                    continue
                i0, i1 = s + k, e - k
                # the references: two rows of each band where the image has them (one noisy
                # pixel must not decide a column)
                ra2 = ra - 1 if ra >= 1 else ra
                rb2 = rb + 1 if rb + 1 < H else rb
                sb = np.int64(acc[j] - s0)
                sg = np.int64(acc[j + 1] - s1)
                sr = np.int64(acc[j + 2] - s2)
                if k == 1:  # the interior's sums: without the run's end rows
                    sb -= np.int64(bgr[s, col, 0]) + np.int64(bgr[e - 1, col, 0])
                    sg -= np.int64(bgr[s, col, 1]) + np.int64(bgr[e - 1, col, 1])
                    sr -= np.int64(bgr[s, col, 2]) + np.int64(bgr[e - 1, col, 2])
                cc[0], cc[1], cc[2] = float(sb) / (i1 - i0), float(sg) / (i1 - i0), float(sr) / (i1 - i0)
                for ch in range(3):
                    kk[ch] = 0.5 * (float(bgr[ra, col, ch]) + float(bgr[ra2, col, ch]))
                    ww[ch] = 0.5 * (float(bgr[rb, col, ch]) + float(bgr[rb2, col, ch]))
                # (a 2-row run's black is its neighbour row, often mixed with the colour: no grey test)
                cid = band_class(kk, cc, ww, lut, black_k, black_white_k, white_k, sat_min, white_sat_max,
                                 white_cast_sat_max, 0.6 if k == 1 else 9.0)
                if cid == 0 and i1 - i0 >= SHADE_RUN_MIN and max(kk[0], max(kk[1], kk[2])) < black_k * max(
                        cc[0], max(cc[1], cc[2])) and _ends_differ(mx, mn, col, i0, i1):
                    cid = _across_a_shade(bgr, col, i0, i1, kk, ww, cc, lut, black_k, black_white_k, white_k,
                                          sat_min, white_sat_max, white_cast_sat_max)
                if cid and k == 1:
                    # an anti-aliased end row that is mostly colour belongs to the band (as with a
                    # class image: the segment's first and last rows are the ones more than half
                    # covered): the brightest channel says how much black, the darkest how much white
                    kmx, cmx = max(kk[0], max(kk[1], kk[2])), max(cc[0], max(cc[1], cc[2]))
                    wmn, cmn = min(ww[0], min(ww[1], ww[2])), min(cc[0], min(cc[1], cc[2]))
                    pa = bgr[s - 1, col]
                    pb = bgr[e, col]
                    fa = (max(float(pa[0]), max(float(pa[1]), float(pa[2]))) - kmx) / max(cmx - kmx, 1.0)
                    fb = (wmn - min(float(pb[0]), min(float(pb[1]), float(pb[2])))) / max(wmn - cmn, 1.0)
                    if fa > 0.5:
                        s -= 1
                    if fb > 0.5:
                        e += 1
                if cid:
                    for i in range(s, e):
                        lab[i, col] = cid
                        for ch in range(3):
                            kref[i, col, ch] = np.uint8(kk[ch] + 0.5)
                            wref[i, col, ch] = np.uint8(ww[ch] + 0.5)
        row = flat[r]
        for j in range(3 * W):
            acc[j] += row[j]
    return lab, kref, wref


@njit(cache=True)
def _column_median(img, c, r0, r1, out):
    """Per-channel medians of column ``c`` of ``img`` over rows r0..r1, into ``out``."""
    for ch in range(3):
        out[ch] = np.median(img[r0:r1, c, ch].astype(np.float64))


@njit(cache=True)
def column_band_class(img, c, t0, t1, v0, v1, b0, b1, lut, black_k, black_white_k, white_k, sat_min,
                      white_sat_max, white_cast_sat_max):
    """:func:`band_class` of column ``c``'s medians over rows t0..t1 (black), v0..v1 (colour) and
    b0..b1 (white) of ``img`` (BGR uint8), without the black's grey test; failing that, as under
    a shade's edge across the colour rows, as the coarse runs are (:func:`_across_a_shade`), or
    across the white band (seed 2 view 286: a soft shadow over the lower white band made its
    median 0.79 of the red's red channel, where its rows next to the red are 0.95 of it)."""
    k, col, w = np.empty(3), np.empty(3), np.empty(3)
    _column_median(img, c, t0, t1, k)
    _column_median(img, c, v0, v1, col)
    _column_median(img, c, b0, b1, w)
    cid = band_class(k, col, w, lut, black_k, black_white_k, white_k, sat_min, white_sat_max, white_cast_sat_max,
                     9.0)
    if cid == 0 and v1 - v0 >= SHADE_RUN_MIN:
        # a shade's edge across the colour band (see _across_a_shade): the colour's top third,
        # the white taken back to its light by the bottom third's brightness against the top's
        q = max(2, (v1 - v0) // 3)
        top, bot = np.empty(3), np.empty(3)
        _column_median(img, c, v0, v0 + q, top)
        _column_median(img, c, v1 - q, v1, bot)
        st, sb = top[0] + top[1] + top[2], bot[0] + bot[1] + bot[2]
        # (no light at all in one third is no shade: a black there, and no factor to take back)
        if st > 0.0 and sb > 0.0 and abs(sb - st) >= max(SHADE_MIN * st, SHADE_MIN_LEVELS):
            for ch in range(3):
                w[ch] *= st / sb
            cid = band_class(k, top, w, lut, black_k, black_white_k, white_k, sat_min, white_sat_max,
                             white_cast_sat_max, 9.0)
    if cid == 0:
        # a shade's edge across the white band: the light falls by one factor in all channels
        # from its near third to its far third, so the white is its near third, in the light
        # of the colour above it
        qb = max(3, (b1 - b0) // 3)
        if b1 - b0 >= 3 * qb:
            near, far = np.empty(3), np.empty(3)
            _column_median(img, c, b0, b0 + qb, near)
            _column_median(img, c, b1 - qb, b1, far)
            sn, sf = near[0] + near[1] + near[2], far[0] + far[1] + far[2]
            shade = sn > 0.0 and sf < (1.0 - SHADE_MIN) * sn
            if shade:
                rho = sf / sn
                for ch in range(3):
                    if abs(far[ch] - rho * near[ch]) > 0.1 * near[ch] + 4.0:
                        shade = False
            if shade:  # (k is the black's median still: the shade's branch above changes only w)
                cid = band_class(k, col, near, lut, black_k, black_white_k, white_k, sat_min, white_sat_max,
                                 white_cast_sat_max, 9.0)
    return cid


@njit(cache=True)
def columns_class(img, y0, y1, c0, c1, k, w, lut, black_k, black_white_k, white_k, sat_min, white_sat_max,
                  white_cast_sat_max):
    """:func:`band_class` of each column c0..c1-1's median colour over rows y0..y1 of ``img``
    (BGR uint8), between the black ``k`` and white ``w`` references of a segment's bands."""
    out = np.zeros(c1 - c0, np.int64)
    col = np.empty(3)
    for c in range(c0, c1):
        _column_median(img, c, y0, y1, col)
        out[c - c0] = band_class(k, col, w, lut, black_k, black_white_k, white_k, sat_min, white_sat_max,
                                 white_cast_sat_max, 0.6)
    return out


@njit(cache=True)
def _box_stride(lab, y, x, h, w, cid, most):
    """The pixels of class ``cid`` in the box (x, y, w, h), and the row and column stride that
    leaves at most about ``most`` of them (a median of a few hundred is as good a reference)."""
    n = 0
    for i in range(y, y + h):
        for j in range(x, x + w):
            if lab[i, j] == cid:
                n += 1
    step = 1
    while n > most * step * step:
        step += 1
    return n, step


@njit(cache=True)
def _gather(images, lab, y, x, h, w, cid, step, vals):
    """The channels of each of ``images`` (BGR, a tuple) at the class-``cid`` pixels of the box
    on a grid of ``step`` into ``vals`` (channel-major, image by image); returns how many."""
    m = 0
    for i in range(y, y + h, step):
        for j in range(x, x + w, step):
            if lab[i, j] == cid:
                q = 0
                for img in images:
                    for ch in range(3):
                        vals[q, m] = img[i, j, ch]
                        q += 1
                m += 1
    return m


@njit(cache=True)
def _box_medians(images, lab, y, x, h, w, cid):
    """Per-channel medians of each of ``images`` (a tuple of BGR images) over the class-``cid``
    pixels of the box (x, y, w, h), one pass for all, on a grid that leaves about 200 of them (a
    median of a few hundred is as good a reference); empty when there are none.  What np.median
    gives, without its overhead, which was most of a segment's cost."""
    n, step = _box_stride(lab, y, x, h, w, cid, 200)
    if n == 0:
        return np.zeros(0)
    nch = 3 * len(images)
    vals = np.empty((nch, n))
    m = _gather(images, lab, y, x, h, w, cid, step, vals)
    if m == 0:  # (the grid missed them all)
        m = _gather(images, lab, y, x, h, w, cid, 1, vals)
    out = np.empty(nch)
    for ch in range(nch):
        out[ch] = np.median(vals[ch, :m])
    return out


@njit(cache=True)
def _normalised_class(px, k, w, lut, sat_min):
    """Colour class of one BGR pixel after the two-point normalisation against the black ``k``
    and white ``w`` references (0 below 0.15 of the white in every channel: black)."""
    n0 = (px[0] - k[0]) / max(w[0] - k[0], 1.0)
    n1 = (px[1] - k[1]) / max(w[1] - k[1], 1.0)
    n2 = (px[2] - k[2]) / max(w[2] - k[2], 1.0)
    if max(n0, max(n1, n2)) >= 0.15:
        return hue_class(max(n0, 0.0), max(n1, 0.0), max(n2, 0.0), lut, sat_min)
    return 0


@njit(cache=True)
def _beside(img, y0, y1, x0, x1, cid, right, wide, k, w, lut, sat_min, classify):
    h, n = y1 - y0, x1 - x0
    if h <= 0 or n <= 0:
        return False
    near = min(3, n)
    hits, column = 0, False
    for c in range(n):
        cnt = 0
        for r in range(y0, y1):
            cl = _normalised_class(img[r, x0 + c], k, w, lut, sat_min) if classify else img[r, x0 + c, 0]
            if cl == cid:
                cnt += 1
        if (c < near) if right else (c >= n - near):
            hits += cnt
        if wide and cnt >= 0.5 * h:
            column = True
    return hits > 0.25 * (near * h) or column


@njit(cache=True)
def class_beside(lab, y0, y1, x0, x1, cid, right, wide):
    """Is class ``cid`` beside a segment in the rows y0:y1 and columns x0:x1 of the class image
    ``lab`` (2-D)?  Yes when it covers over a quarter of the 3 columns nearest the segment
    (the right side's first, the left side's last), or, if ``wide``, half of any one column."""
    lab3 = lab.reshape(lab.shape[0], lab.shape[1], 1)
    z = np.zeros(3)
    return _beside(lab3, y0, y1, x0, x1, cid, right, wide, z, z, np.zeros(256, np.uint8), 0.0, False)


@njit(cache=True)
def colour_beside(small, y0, y1, x0, x1, cid, right, wide, k, w, lut, sat_min):
    """:func:`class_beside` on the BGR image ``small``, its pixels classified against the
    segment's black ``k`` and white ``w`` references (same panel, same light)."""
    return _beside(small, y0, y1, x0, x1, cid, right, wide, k, w, lut, sat_min, True)


HIGHLIGHT_OFF_MAX = 0.12  # how far (normalised, any channel) a highlight's colour may lie off its line
HIGHLIGHT_DIM_MAX = 0.04  # how much darker than the ink (normalised) a channel may be under one: noise


@njit(cache=True)
def _towards_sensor_white(px, k, w, pc):
    """Is pixel ``px`` the ink of normalised colour ``pc`` with a highlight added: on the line
    from ``pc`` towards the sensor's white (255 in every channel) normalised against the black
    ``k`` and white ``w``, within ``HIGHLIGHT_OFF_MAX``?  A glossy print's highlight adds the
    same light to every channel of the camera, up to its clipping; normalised against a warm
    paper (its blue the dimmest) that is no grey but a blue-white, and a red ink under it turns
    magenta (real light: (0.96, 0.31, 0.61) RGB against the ink's (0.95, 0.10, 0.15))."""
    dn, dd, dp = 0.0, 0.0, 0.0
    n, s = np.empty(3), np.empty(3)
    for ch in range(3):
        span = max(w[ch] - k[ch], 1.0)
        n[ch] = (px[ch] - k[ch]) / span - pc[ch]
        s[ch] = (255.0 - k[ch]) / span - pc[ch]
        dn += n[ch] * s[ch]
        dd += s[ch] * s[ch]
    if dd <= 0.0:
        return False
    t = min(max(dn / dd, 0.0), 1.0)
    for ch in range(3):
        if n[ch] < -HIGHLIGHT_DIM_MAX:
            return False  # a highlight takes no light away (a blend with the next ink does)
        dp = max(dp, abs(n[ch] - t * s[ch]))
    return t > 0.0 and dp <= HIGHLIGHT_OFF_MAX


@njit(cache=True)
def _panel_column(small, c, yt, yb, wy0, wy1, cid, k, w, pc, lut, sat_min):
    """Does coarse column ``c`` continue a segment of class ``cid`` and normalised colour ``pc``:
    its mid-band rows yt:yb mostly of that class and of that colour up to a grey added (a
    highlight: the channels' differences from ``pc`` within 0.25 of each other, or on the line
    towards the sensor's white, :func:`_towards_sensor_white`) or taken away (0.35 darker at
    most), and its rows wy0:wy1 (the white band below) mostly white, all
    against the segment's black ``k`` and white ``w`` references?"""
    n_c, n_w = 0, 0
    for r in range(yt, yb):
        px = small[r, c]
        if _normalised_class(px, k, w, lut, sat_min) == cid:
            lo, hi = 1e9, -1e9
            for ch in range(3):
                d = (px[ch] - k[ch]) / max(w[ch] - k[ch], 1.0) - pc[ch]
                lo, hi = min(lo, d), max(hi, d)
            if (hi - lo <= 0.25 and lo >= -0.35) or _towards_sensor_white(px, k, w, pc):
                n_c += 1
    for r in range(wy0, wy1):
        lo, hi = 1e9, -1e9
        for ch in range(3):
            v = (small[r, c, ch] - k[ch]) / max(w[ch] - k[ch], 1.0)
            lo, hi = min(lo, v), max(hi, v)
        if lo >= 0.7 and hi <= 1.4:
            n_w += 1
    return 2 * n_c >= yb - yt and 2 * n_w >= wy1 - wy0


@njit(cache=True)
def grow_segment(small, x0, x1, yt, yb, wy0, wy1, cid, k, w, pc, lut, sat_min, width_max, step):
    """The last column of a segment (coarse columns x0:x1) grown sideways (``step`` -1: left,
    +1: right) through the columns that continue its panel (:func:`_panel_column`; one odd
    column is skipped), up to ``width_max`` columns wide in all.

    A glossy print's highlight on the black band, or across the colour, cuts the colour's
    vertical runs short of the black band, so those columns lose the banding and a panel
    comes out of the banded search in pieces, or as a piece: its edge beside the highlight is
    no border.  Against a wall of the panel's own colour growth stops, since the white band
    does not go on there."""
    H, W = small.shape[0], small.shape[1]
    yt, yb, wy0, wy1 = max(0, yt), min(H, yb), max(0, wy0), min(H, wy1)
    edge = x0 if step < 0 else x1 - 1
    if yb <= yt or wy1 <= wy0:
        return edge
    c, miss = edge + step, 0
    partner = 4 if cid == 1 else (1 if cid == 4 else -1)  # the other panel's ink beside B
    while 0 <= c < W and ((x1 - c) if step < 0 else (c - x0 + 1)) <= width_max:
        if _panel_column(small, c, yt, yb, wy0, wy1, cid, k, w, pc, lut, sat_min):
            edge, miss = c, 0
        else:
            miss += 1
            if miss > 1 or _mostly_ink(small, c, yt, yb, partner, k, w, lut, sat_min):
                break  # a column of the other panel's ink is B's border, not a highlight to skip
        c += step
    return edge


@njit(cache=True)
def _mostly_ink(small, c, yt, yb, cid, k, w, lut, sat_min):
    """Are most of coarse column ``c``'s rows yt:yb an ink of class ``cid`` against ``k`` and
    ``w``: of that class and no brighter than the paper (a clipped highlight under a warm light
    normalises to a bright blue-white, which is no blue ink)?"""
    n = 0
    for r in range(yt, yb):
        px = small[r, c]
        bright = 0.0
        for ch in range(3):
            bright = max(bright, (px[ch] - k[ch]) / max(w[ch] - k[ch], 1.0))
        if bright <= 1.1 and _normalised_class(px, k, w, lut, sat_min) == cid:
            n += 1
    return 2 * n > yb - yt


@njit(cache=True)
def _run_end(small, c, r, stop, step, cid, k, w, lut, sat_min):
    """The last row of the run of class ``cid`` from row ``r`` of coarse column ``c`` going
    ``step`` (-1 up, +1 down), not reaching ``stop``; one odd pixel is bridged."""
    end, miss, i = r, 0, r + step
    while i != stop:
        if _normalised_class(small[i, c], k, w, lut, sat_min) == cid:
            end, miss = i, 0
        else:
            miss += 1
            if miss > 1:
                break
        i += step
    return end


@njit(cache=True)
def colour_rows(small, c, r, r_lo, r_hi, cid, k, w, lut, sat_min):
    """The first and last row of the run of class ``cid`` through row ``r`` of coarse column
    ``c`` (one odd pixel is bridged), within rows r_lo:r_hi."""
    r_lo, r_hi = max(0, r_lo), min(small.shape[0], r_hi)
    return (_run_end(small, c, r, r_lo - 1, -1, cid, k, w, lut, sat_min),
            _run_end(small, c, r, r_hi, 1, cid, k, w, lut, sat_min))


@njit(cache=True)
def closed_class_mask(lab, cid):
    """The pixels of class ``cid`` in ``lab`` (0/1, uint8), closed along each row by 3 pixels (a
    gap of up to 2 pixels between two of them filled: a column lost to noise must not cut a
    segment in two), as OpenCV's MORPH_CLOSE with a 1 x 3 kernel gives it; and their number
    before the closing."""
    H, W = lab.shape
    out = np.empty((H, W), np.uint8)
    n = 0
    for y in range(H):
        # (branch-free, so compiled to vector instructions: most rows have none of the class,
        # and the closing below is then skipped; two class masks of a frame 130 -> 40 us)
        m = 0
        for x in range(W):
            v = np.uint8(1) if lab[y, x] == cid else np.uint8(0)
            out[y, x] = v
            m += np.int64(v)
        if m == 0:
            continue
        n += m
        # a pixel is set after the closing when it is set, or lies in a gap of 1 or 2 pixels
        # between two set pixels of its row (its dilation and erosion by 3 pixels), or is the
        # row's end pixel next to a set one (outside the image the erosion sees no gap)
        last = -1
        for x in range(W):
            if lab[y, x] == cid:
                if last >= 0 and 1 < x - last <= 3:
                    for k in range(last + 1, x):
                        out[y, k] = 1
                last = x
        if W >= 2:
            if lab[y, 1] == cid:
                out[y, 0] = 1
            if lab[y, W - 2] == cid:
                out[y, W - 1] = 1
    return out, n


@njit(cache=True)
def _without_spurs(mask, x, y, bw, bh, width_max, share):
    """The box's rows (top, height) without the spurs at its top and bottom: rows of at most
    ``width_max`` pixels of ``mask`` and under ``share`` of its widest row.  Where a dark line
    crosses the black band, a column or two of it can pass for the colour and reach up from the
    segment, and its box then held too little of the colour to count as a segment."""
    if bh < 2:
        return y, bh
    rows = np.zeros(bh, np.int64)
    for r in range(bh):
        n = 0
        for c in range(x, x + bw):
            if mask[y + r, c]:
                n += 1
        rows[r] = n
    if rows[0] > width_max and rows[bh - 1] > width_max:
        return y, bh  # (the usual case)
    limit = share * rows.max()
    t, b = 0, bh
    while t < b and rows[t] <= width_max and rows[t] < limit:
        t += 1
    while b > t and rows[b - 1] <= width_max and rows[b - 1] < limit:
        b -= 1
    return y + t, b - t


@njit(cache=True)
def _column_span(mask, c, y, bh):
    """The first and last row of ``mask``'s column ``c`` within rows ``y..y+bh-1`` that are set
    (relative to ``y``), or (-1, -1)."""
    first, last = -1, -1
    for r in range(bh):
        if mask[y + r, c]:
            if first < 0:
                first = r
            last = r
    return first, last


@njit(cache=True)
def segment_boxes(mask, boxes, min_area, width_max=2, share=0.15):
    """The colour segments among the bounding ``boxes`` (x, y, w, h per row) of ``mask``'s
    regions: each box without its spurs (:func:`_without_spurs`), kept when it is 3 rows or
    more, ``min_area`` pixels or more, at most ~1.4 times wider than tall face-on (3h + 2; one
    column is enough: a panel seen near edge-on is a thin strip) and at least half set.
    Returns one row per kept box: x, y, w, h and the first and last set rows of the columns
    one in from each end (the end column is often a partly covered, anti-aliased one; the end
    columns themselves below 4 columns), relative to the box's top."""
    out = np.empty((boxes.shape[0], 8), np.int64)
    n = 0
    for i in range(boxes.shape[0]):
        x, y, bw, bh = boxes[i, 0], boxes[i, 1], boxes[i, 2], boxes[i, 3]
        y, bh = _without_spurs(mask, x, y, bw, bh, width_max, share)
        if bh < 3 or bw * bh < min_area or bw > 3 * bh + 2:
            continue
        cnt = 0
        for r in range(y, y + bh):
            for c in range(x, x + bw):
                if mask[r, c]:
                    cnt += 1
        if cnt < 0.5 * bw * bh:
            continue
        li, ri = (1, bw - 2) if bw >= 4 else (0, bw - 1)
        l0, l1 = _column_span(mask, x + li, y, bh)
        r0, r1 = _column_span(mask, x + ri, y, bh)
        if l0 < 0 or r0 < 0:
            continue
        out[n, 0], out[n, 1], out[n, 2], out[n, 3] = x, y, bw, bh
        out[n, 4], out[n, 5], out[n, 6], out[n, 7] = l0, l1, r0, r1
        n += 1
    return out[:n]


@njit(cache=True)
def levels_of(light, tone, slack):
    """Colours in linear light (n x 3) as levels, under the camera's response ``tone`` (the light
    of each level, rising); all NaN where one lies more than ``slack`` off its scale, or is NaN."""
    out = np.empty(light.shape)
    lo, hi = tone[0], tone[tone.shape[0] - 1]
    for i in range(light.shape[0]):
        for ch in range(light.shape[1]):
            x = light[i, ch]
            if not (lo - slack <= x <= hi + slack):
                out[:] = np.nan
                return out
            x = min(max(x, lo), hi)
            j = np.searchsorted(tone, x, "right")  # tone[j - 1] <= x < tone[j]
            if j >= tone.shape[0]:
                out[i, ch] = tone.shape[0] - 1
            else:
                out[i, ch] = j - 1 + (x - tone[j - 1]) / (tone[j] - tone[j - 1])
    return out


@njit(cache=True)
def grow_piece(small, lab, kref, wref, x, y, bw, bh, cid, lut, sat_min):
    """A segment (coarse box x, y, bw, bh of class ``cid`` in ``lab``) grown to its panel, in one
    call: its black and white references (the medians of ``kref`` and ``wref``, what the banded
    search judged its pixels against) and its ink's median colour,
    normalised against them, from the pixels of the box in that class; then
    :func:`grow_segment` to each side (a growth of one column is the mixed column at a border,
    which the box already places, and is not taken), and at each grown end the rows of the
    colour there (:func:`colour_rows`, one column in).  Returns [x0, x1, top_l, bot_l, top_r,
    bot_r, black (3), white (3)], coarse pixels, the rows -1 where that end did not grow; all
    -1 when the box holds no pixel of the class."""
    out = np.full(12, -1.0)
    med = _box_medians((kref, wref, small), lab, y, x, bh, bw, cid)
    if len(med) == 0:
        return out
    k, w = med[:3], med[3:6]
    out[6:] = med[:6]
    out[0], out[1] = x, x + bw
    if bw < 2:  # a one-column strip (a panel seen edge-on, a mixed column): no ink to go on
        return out
    pc = np.empty(3)
    for ch in range(3):
        pc[ch] = (med[6 + ch] - k[ch]) / max(w[ch] - k[ch], 1.0)
    yt, yb = y + bh // 4, y + bh - bh // 4
    wy0 = y + bh + (1 if bh >= 4 else 0)
    wy1 = wy0 + max(1, int(0.3 * bh))
    width_max = int(1.5 * bh) + 2
    x0 = grow_segment(small, x, x + bw, yt, yb, wy0, wy1, cid, k, w, pc, lut, sat_min, width_max, -1)
    x1 = grow_segment(small, x, x + bw, yt, yb, wy0, wy1, cid, k, w, pc, lut, sat_min, width_max, 1) + 1
    mid = y + bh // 2
    if x0 <= x - 2:
        out[0] = x0
        out[2], out[3] = colour_rows(small, x0 + 1, mid, y - bh // 2, y + bh + bh // 2, cid, k, w, lut, sat_min)
    if x1 >= x + bw + 2:
        out[1] = x1
        out[4], out[5] = colour_rows(small, x1 - 2, mid, y - bh // 2, y + bh + bh // 2, cid, k, w, lut, sat_min)
    return out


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


# a border row's ramp (the standard deviation of its steps in light, pixels): up to the first,
# mixed as levels (a sharp edge, which a JPEG's chroma spreads); from the second on, mixed as
# light (a motion blur: a 6-px box has 1.73 px).  Chosen on real-light seeds 0-2 (u_B median
# 0.202 -> 0.190 px), checked on 3-5 (0.197 -> 0.177 px)
SHARP_RAMP_PX = 1.1
BLURRED_RAMP_PX = 1.7
# a band edge's ramp is the optics' and the chroma's (a motion blur is horizontal): within this
# of the edge (pixels); a symmetric ramp wider than that is cut evenly, so it stays unbiased.
# Real-light dl median, 12 band columns: 1.17 % with all samples, 0.93 % (seeds 0-2; 0.87 % on 3-5)
BAND_EDGE_REACH_PX = 1.0


@njit(cache=True)
def _edges(img, start, t, g, n_groups, vertical, kn, pooled, sign, wts, min_contrast, tone, e):
    """The area-method edge of every profile, in pixels along it, into ``e`` (NaN: no edge);
    returns the profiles (N x max kn).

    Profile n samples ``kn[n]`` pixels from ``start[n]`` down column ``t[n]`` (``vertical``)
    or along row ``t[n]``, each the pixel's BGR weighted by ``wts[n]``.  The area method is
    exact only where the pixels are a mix of the two sides, and a row (a border) is mixed two
    ways: a motion blur mixes light, not the levels of a camera's tone curve (a dark-to-bright
    step blurred by 14 px in light, read as sRGB levels, came out 2.2 px towards its dark side);
    a JPEG's chroma subsampling mixes levels, over 2 px (the R - B of a red|blue border is all
    chroma).  So a row's edge is found both after ``tone`` (the linear light of each level)
    and in levels, and the two are blended by the width of the group's ramp (the spread of its
    steps, in light): levels up to ``SHARP_RAMP_PX``, light from ``BLURRED_RAMP_PX`` on.  Under
    real light that took the u_B median of unblurred views from 0.16 to 0.13 px.  The levels either side
    are the means of its first and last two samples (the end samples alone in a window of 5
    or fewer, which a blurred edge fills), pooled over the profiles of its group
    unless ``pooled`` is False for it.  A profile whose levels differ by less than
    ``min_contrast`` camera levels in the direction ``sign`` (+1 rising, -1 falling, 0 either)
    has no edge."""
    H, W = img.shape[0], img.shape[1]
    N = start.shape[0]
    kmax = kn.max()
    prof = np.zeros((N, kmax))
    lev = np.zeros((N, kmax))  # a row's samples in camera levels (prof: in light)
    a, b, ae, be = np.empty(N), np.empty(N), np.zeros(N), np.zeros(N)
    ga, gb, gae, gbe, gn = (np.zeros(n_groups), np.zeros(n_groups), np.zeros(n_groups), np.zeros(n_groups),
                            np.zeros(n_groups))
    for n in range(N):
        w0, w1, w2 = wts[n, 0], wts[n, 1], wts[n, 2]
        k = kn[n]
        ends = 1 if k <= 5 else 2  # a window squeezed by a strip: the end samples are the nearest to a plateau
        for i in range(k):
            if vertical[n]:
                rr, cc = min(max(start[n] + i, 0), H - 1), t[n]
            else:
                rr, cc = t[n], min(max(start[n] + i, 0), W - 1)
            p0, p1, p2 = img[rr, cc, 0], img[rr, cc, 1], img[rr, cc, 2]
            v = p0 * w0 + p1 * w1 + p2 * w2
            lev[n, i] = v
            prof[n, i] = v if vertical[n] else tone[p0] * w0 + tone[p1] * w1 + tone[p2] * w2
            if i < ends:
                ae[n] += v
            elif i >= k - ends:
                be[n] += v
        if k <= 5:
            a[n], b[n] = 2.0 * prof[n, 0], 2.0 * prof[n, k - 1]
            ae[n], be[n] = 2.0 * ae[n], 2.0 * be[n]
        else:
            a[n] = prof[n, 0] + prof[n, 1]
            b[n] = prof[n, k - 2] + prof[n, k - 1]
        gi = g[n]
        ga[gi] += a[n]
        gb[gi] += b[n]
        gae[gi] += ae[n]
        gbe[gi] += be[n]
        gn[gi] += 1.0
    e_lev = np.zeros(N)
    m0, m2 = np.zeros(n_groups), np.zeros(n_groups)  # per group: its rows' steps, and their spread
    for n in range(N):
        if pooled[n]:
            gi = g[n]
            a[n], b[n] = ga[gi] / gn[gi], gb[gi] / gn[gi]
            ae[n], be[n] = gae[gi] / gn[gi], gbe[gi] / gn[gi]
        de = 0.5 * (be[n] - ae[n])  # the contrast, in the camera's levels
        lo, hi = 0.5 * a[n], 0.5 * b[n]
        d = hi - lo
        if (abs(de) if sign[n] == 0 else de * sign[n]) < min_contrast[n] or d * de <= 0.0:
            e[n] = np.nan
            continue
        s = 0.0
        for i in range(kn[n]):
            s += min(max((prof[n, i] - lo) / d, 0.0), 1.0)
        e[n] = start[n] + kn[n] - 0.5 - s
        if vertical[n]:
            # a band edge (no motion blur across it): the samples beyond BAND_EDGE_REACH_PX of
            # it are its plateaus exactly, so their noise is left out (twice, from the last edge)
            for _ in range(2):
                s = 0.0
                for i in range(kn[n]):
                    x = start[n] + i - e[n]
                    s += 0.0 if x < -BAND_EDGE_REACH_PX else (
                        1.0 if x > BAND_EDGE_REACH_PX else min(max((prof[n, i] - lo) / d, 0.0), 1.0))
                e[n] = start[n] + kn[n] - 0.5 - s
            continue
        s, f0 = 0.0, 0.0
        for i in range(kn[n]):
            s += min(max((lev[n, i] - 0.5 * ae[n]) / de, 0.0), 1.0)
            f = min(max((prof[n, i] - lo) / d, 0.0), 1.0)
            if i > 0:  # the signed step between samples i-1 and i: a plateau's noise cancels out
                x = start[n] + i - 0.5 - e[n]
                m0[g[n]] += f - f0
                m2[g[n]] += (f - f0) * x * x
            f0 = f
        e_lev[n] = start[n] + kn[n] - 0.5 - s
    for n in range(N):
        if vertical[n] or not np.isfinite(e[n]):
            continue
        j = g[n]
        spread = np.sqrt(m2[j] / m0[j]) if m0[j] > 0.0 and m2[j] > 0.0 else 0.0
        w = min(max((spread - SHARP_RAMP_PX) / (BLURRED_RAMP_PX - SHARP_RAMP_PX), 0.0), 1.0)
        e[n] = w * e[n] + (1.0 - w) * e_lev[n]
    return prof


@njit(cache=True)
def _ramp_fills(prof, kn, role, sign, first, j, N, g):
    """Does border group ``j``'s profile still slope at either end of its window, as a step
    blurred wider than the window does (a horizontal motion blur)?  Then its end samples are
    no plateaus, and the area method returns the window's centre.  An end slopes when its
    rise over two samples, averaged over the group's rows, is over a tenth of the step (a ramp
    across the window rises 2/(K-1) of it) and over three standard errors of that mean
    (the rows' noise, which a window made wider would only add to)."""
    K = kn[first[j]]
    if K < 7:
        return False
    sd, sl, sl2, sr, sr2 = 0.0, 0.0, 0.0, 0.0, 0.0
    c = 0
    for n in range(first[j], N):
        if g[n] != j:
            break
        if role[n] <= 1:
            p = prof[n]
            dl, dr = p[2] - p[0], p[K - 1] - p[K - 3]
            sd += p[K - 1] + p[K - 2] - p[0] - p[1]
            sl += dl
            sl2 += dl * dl
            sr += dr
            sr2 += dr * dr
            c += 1
    if c < 3:
        return False
    sg = sign[first[j]]
    d = 0.5 * sd / c
    if sg < 0 or (sg == 0 and d < 0):
        d, sl, sr = -d, -sl, -sr
    if d <= 0:
        return False
    for s1, s2 in ((sl, sl2), (sr, sr2)):
        mu = s1 / c
        se = math.sqrt(max(s2 / c - mu * mu, 0.0) / (c - 1))
        if mu > 0.1 * d and mu > 3.0 * se:
            return True
    return False


@njit(cache=True)
def refine_profiles(img, start, t, g, n_groups, vertical, kn, half, pooled, sign, wts, min_contrast,
                    role, is_border, border_mid, border_r, border_rmax, peer, mean, ridge, k, rms_max, tone, toward):
    """Edges and grouped line fits of one frame's profiles, in up to four passes.

    ``role`` per profile: 0 ordinary, 1 a silhouette border's colour-band row, 2 its black
    band row, 3 its white band row.  A silhouette's band rows count only when their median edge is within
    0.5 px of the colour rows', unless the colour rows found an edge in under half their rows and
    the black and white rows agree with each other (each 2 or more, medians within 0.5 px): then
    the band rows are the border and the colour rows are dropped (a wall of nearly the panel's
    colour beside it: the colour band's step is lost in noise, the bands' is not).  After the first pass, windows found off-centre are moved
    (a border group whose line at ``border_mid`` is far from its window's centre for its
    half-width ``border_r``; a band profile whose edge is so near an end that a plateau
    sample may be mixed; a border group whose window a blurred step fills, widened towards
    ``border_rmax``) and everything is run again, up to four passes in all.  ``start``,
    ``kn``, ``half`` and ``border_r`` are updated in place.  A border group with a ``peer``
    (>= 0: a silhouette's, whose background is unknown) is widened only to its peer's width.  A widened border whose line
    then fails (no point, or an rms over ``rms_max``: texture beside a silhouette, not a
    blur) keeps the line it had before it was widened.  ``tone``: the linear light of each
    level, for the border rows (:func:`_edges`).  ``toward`` per group: +1 (-1) a silhouette's
    border with a strip right (left) of it (a panel seen edge-on): its window is not re-centred
    towards the strip, which would bring the strip's far edge into it (a 2-px strip moved by
    1 px: its border not found; by 1/2 px: B 0.5 px off).  A window widened for a blurred step
    is still centred on its edge.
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
    widened = np.zeros(n_groups, np.bool_)
    before = np.zeros((n_groups, 4))  # a widened border's line before it was widened
    rows_before = np.zeros((n_groups, 3), np.int64)
    passes = 4
    for it in range(passes):
        prof = _edges(img, start, t, g, n_groups, vertical, kn, pooled, sign, wts, min_contrast, tone, e)
        for j in range(n_groups):  # silhouettes: band rows must agree with the colour rows
            if not is_border[j] or first[j] < 0:
                continue
            ec, eb = [], []
            ek, ew = [0.0 for _ in range(0)], [0.0 for _ in range(0)]  # typed: numba infers no type from []
            n_colour = 0
            for n in range(first[j], N):
                if g[n] != j:
                    break
                n_colour += role[n] == 1
                if role[n] == 1 and np.isfinite(e[n]):
                    ec.append(e[n])
                elif role[n] >= 2 and np.isfinite(e[n]):
                    eb.append(e[n])
                    if role[n] == 2:
                        ek.append(e[n])
                    else:
                        ew.append(e[n])
            rows[j, :] = 0
            rows[j, 0] = len(ec)
            if len(ec) >= 2 and len(eb) > 0 and abs(np.median(np.array(ec)) - np.median(np.array(eb))) > 0.5:
                # against a wall of nearly the panel's own colour the colour rows' edges are few
                # and scattered, while the spine's edge shows in the black and the white band
                # alike: there the band rows are the border, not the colour rows
                bands_agree = len(ek) >= 2 and len(ew) >= 2 and \
                    abs(np.median(np.array(ek)) - np.median(np.array(ew))) <= 0.5
                drop = 1 if bands_agree and 2 * len(ec) < n_colour else 2
                for n in range(first[j], N):
                    if g[n] != j:
                        break
                    if (role[n] == 1) if drop == 1 else (role[n] >= 2):
                        e[n] = np.nan
                if drop == 1:
                    rows[j, 0], rows[j, 1], rows[j, 2] = 0, len(ek), len(ew)
            else:
                for n in range(first[j], N):
                    if g[n] != j:
                        break
                    if role[n] >= 2 and np.isfinite(e[n]):
                        rows[j, role[n] - 1] += 1
        c0, c1, cnt, rms = fit_lines(tf, e, g, n_groups, k, mean, ridge)
        if it == passes - 1:
            break
        moved = False
        for j in range(n_groups):
            if not is_border[j] or cnt[j] < 1:
                continue
            rj = border_r[j]
            u_new = c0[j] + c1[j] * border_mid[j]
            if peer[j] >= 0:
                wide = border_r[peer[j]] > rj and rj < border_rmax[j]
                r2 = min(border_rmax[j], border_r[peer[j]])
            else:
                wide = rj < border_rmax[j] and _ramp_fills(prof, kn, role, sign, first, j, N, g)
                r2 = min(border_rmax[j], max(rj + 2, (3 * rj + 1) // 2))
            if wide:
                cu = int(np.rint(u_new)) - r2
                if 0 <= cu <= W - (2 * r2 + 1):
                    if not widened[j]:
                        widened[j] = True
                        before[j, 0], before[j, 1], before[j, 2], before[j, 3] = c0[j], c1[j], cnt[j], rms[j]
                        rows_before[j, :] = rows[j, :]
                    border_r[j] = r2
                    for n in range(first[j], N):
                        if g[n] != j:
                            break
                        start[n], kn[n], half[n] = cu, 2 * r2 + 1, r2
                    moved = True
                    continue
            cu = int(np.rint(u_new)) - rj
            centre = start[first[j]] + rj
            if toward[j] * (cu - start[first[j]]) > 0:
                continue  # not onto a silhouette's strip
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
    for j in range(n_groups):
        if widened[j] and (cnt[j] < 1 or rms[j] > rms_max) and before[j, 2] >= 1:
            c0[j], c1[j], cnt[j], rms[j] = before[j, 0], before[j, 1], before[j, 2], before[j, 3]
            rows[j, :] = rows_before[j, :]
    return c0, c1, cnt, rms, rows


@njit(cache=True)
def band_steps(img, rows, ins, outs):
    """Per band (``rows``: 3 x 2, first and past rows of the black band, the colour and the
    white band) the largest channel change of its median colour from columns ``ins`` to columns
    ``outs`` of ``img`` (BGR uint8), over that channel's span from the inside's black to its
    white (at least 48 levels).  At most 16 rows of a band are taken, evenly spaced."""
    med = np.empty((3, 2, 3))
    for b in range(3):
        r0, r1 = rows[b, 0], rows[b, 1]
        step = max(1, (r1 - r0) // 16)
        nr = (r1 - r0 + step - 1) // step
        for side in range(2):
            cs = ins if side == 0 else outs
            vals = np.empty(nr * cs.shape[0])
            for ch in range(3):
                n = 0
                for r in range(r0, r1, step):
                    for c in cs:
                        vals[n] = img[r, c, ch]
                        n += 1
                med[b, side, ch] = np.median(vals[:n])
    out = np.empty(3)
    for b in range(3):
        m = 0.0
        for ch in range(3):
            scale = max(med[2, 0, ch] - med[0, 0, ch], 48.0)
            m = max(m, abs(med[b, 1, ch] - med[b, 0, ch]) / scale)
        out[b] = m
    return out


_warm = False


def warm_up() -> None:
    """Load (or compile) every kernel for the argument types the detector passes, once per
    process: the first call of a numba function costs ~0.5 s even from the disk cache, which
    must not land in the first cycle of a control loop."""
    global _warm
    if _warm:
        return
    u8 = np.zeros((8, 8, 3), np.uint8)
    lut = np.zeros(256, np.uint8)
    banded_runs(u8, lut, 8.0, 1.35, 0.9, 0.55, 0.85, 0.3, 0.15, 0.5)
    class_beside(np.ones((8, 8), np.uint8), 0, 2, 0, 2, 1, True, True)
    colour_beside(u8, 0, 2, 0, 2, 1, True, True, np.zeros(3), np.ones(3), lut, 0.3)
    grow_piece(u8, np.ones((8, 8), np.uint8), u8, u8, 2, 1, 2, 3, 1, lut, 0.3)
    segment_boxes(np.ones((8, 8), np.uint8), np.array([[0, 0, 4, 4]], np.int64), 5)
    closed_class_mask(np.ones((8, 8), np.uint8), 1)
    levels_of(np.zeros((3, 3)), np.arange(256, dtype=np.float64), 5.0)
    levels_of(np.zeros((4, 3))[3:], np.arange(256, dtype=np.float64), 5.0)
    band_class(np.zeros(3), np.ones(3), np.ones(3), lut, 0.9, 0.55, 0.85, 0.3, 0.15, 0.5, 0.6)
    column_band_class(u8, 1, 0, 2, 3, 5, 6, 8, lut, 0.9, 0.55, 0.85, 0.3, 0.15, 0.5)
    columns_class(u8, 1, 4, 0, 3, np.zeros(3), np.ones(3), lut, 0.9, 0.55, 0.85, 0.3, 0.15, 0.5)
    band_steps(u8, np.array([[0, 2], [3, 5], [6, 8]], np.int64), np.array([0, 1], np.int64), np.array([5, 6], np.int64))
    i64, f64, yes = np.zeros(2, np.int64), np.zeros(2), np.ones(2, np.bool_)
    one = np.ones(1, np.bool_)
    refine_profiles(np.zeros((8, 8, 3), np.uint8), i64.copy(), i64, i64, 1, yes, np.full(2, 5, np.int64),
                    np.full(2, 2, np.int64), yes, f64, np.zeros((2, 3)), np.ones(2), i64, one, np.zeros(1),
                    np.zeros(1, np.int64), np.zeros(1, np.int64), np.full(1, -1, np.int64), np.zeros(1), np.zeros(1), 3.0, 1.5,
                    np.arange(256, dtype=np.float64), np.zeros(1, np.int64))
    fit_lines(f64, f64, i64, 1, 3.0, np.zeros(1), np.zeros(1))
    # the junction planner and assembly (vision/junction_kernels), through the refiner itself,
    # so that they load for the very types it passes: a pair, L beside it, and a silhouette
    from vdock.vision.junctions import JunctionJob, JunctionRefiner, Segment
    img = np.zeros((40, 40, 3), np.uint8)
    img[10:30, 20:] = 200
    red = Segment("red", 8, 10, 12, 20, 9.5, 9.5, 29.5, 29.5, 1.0)
    blue = Segment("blue", 20, 10, 12, 20, 9.5, 9.5, 29.5, 29.5, 1.0)
    JunctionRefiner(5).refine(img, [JunctionJob(red, blue, ("red", "blue")),
                                    JunctionJob(None, red, ("green", "red"), need_bottom=False)])
    JunctionRefiner(5).refine(img, [JunctionJob(None, blue, ("bg", "blue"))])
    # (a camera without distortion refines in one call, refine_jobs; with it, the three calls
    # around the lens model's slopes)
    JunctionRefiner(5, vertical_slope=lambda u, v: np.zeros(len(u))).refine(
        img, [JunctionJob(red, blue, ("red", "blue")), JunctionJob(None, blue, ("bg", "blue"))])
    # the blurred band's model (vision/blurred_border), on a band that does look blurred
    # and a silhouette's (any silhouette's bands are modelled)
    from vdock.vision.blurred_border import blurred_pair, blurred_silhouette
    ramp = np.clip((np.arange(40) - 12) * 16, 0, 255).astype(np.uint8)
    ramps = np.ascontiguousarray(np.broadcast_to(ramp[None, :, None], (40, 40, 3)))
    blurred_pair(ramps, np.arange(256, dtype=np.float64), 10.0, 30.0, 12.0, 20.0, 28.0)
    blurred_silhouette(ramps, np.arange(256, dtype=np.float64), 15.0, 25.0, 20.0, 28.0)
    _warm = True

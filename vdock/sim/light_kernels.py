"""The real-light camera model's per-frame pixel work in one compiled pass (numba).

:meth:`vdock.sim.real_light.Light.apply` draws the frame's random parameters and
hands them here; this does, row by row and without full-frame temporaries, what
used to be a dozen float32 numpy passes: sRGB decode, vignetting and shadow
gain, channel gains, the specular highlight, the horizontal motion blur (a
running sum, BORDER_REPLICATE as ``cv2.filter2D`` had), the defocus (a separable
Gaussian with OpenCV's taps and BORDER_REFLECT_101, as ``cv2.GaussianBlur``),
shot plus read noise and sRGB encode.  The noise is read from a fixed bank of
standard normals at a random place per row (:func:`noise_bank`), not drawn anew.
The sRGB curves are polynomials (errors below 3e-6 decoding, and 0.021 of a level
encoding, against the exact curve), not lookup tables: the compiler vectorises
arithmetic, not table look-ups, and that is most of the speed.  Each row's loops are
written so that they vectorise (no calls or narrowing stores inside a long loop, no
negative indices): check with ``inspect_asm`` for packed (ymm) instructions after a change.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

def _nodes(lo: float, deg: int) -> tuple[float, float, np.ndarray]:
    """Chebyshev nodes on [lo, 1] for a degree-``deg`` interpolation (close to the least maximum
    error): (mid, half, z), the nodes being mid + half z."""
    return (1.0 + lo) / 2, (1.0 - lo) / 2, np.cos(np.pi * (np.arange(deg + 1) + 0.5) / (deg + 1))


def _fit(f, lo: float, deg: int) -> tuple[float, float, np.ndarray]:
    """A polynomial for ``f`` on [lo, 1] in z = (t - mid) / half: (mid, half, coefficients high first)."""
    mid, half, z = _nodes(lo, deg)
    return mid, half, np.polyfit(z, f(mid + half * z), deg).astype(np.float32)


def _fit_t(f, lo: float, deg: int) -> np.ndarray:
    """A polynomial for ``f`` on [lo, 1] in t itself (coefficients high first, float32): one
    operation a value fewer than in z, and as exact in float32 at degree 8 (tested)."""
    mid, half, z = _nodes(lo, deg)
    t = mid + half * z
    return np.polyfit(t, f(t), deg).astype(np.float32)


# decode: u = level / 255 above 0.04045 -> linear; encode: t = sqrt(x) above 0.0031308 -> level + 1/2
# (the rounding's half folded in) 0.5 .. 255.5; in sqrt(x), one square root a value, degree 8: 0.021
# of a level at most off the exact curve, far below the read noise (x ** 0.25 would be exact but two)
_DEC = _fit(lambda u: ((u + 0.055) / 1.055) ** 2.4, 0.04045, 7)
_ENC = _fit_t(lambda t: 255.0 * (1.055 * t ** (2 / 2.4) - 0.055) + 0.5, 0.0031308 ** 0.5, 8)


@njit(cache=True, fastmath=True, inline="always")
def _horner(c, z):
    """Degree 7, unrolled (a loop here would keep the caller's loop from vectorising)."""
    return ((((((c[0] * z + c[1]) * z + c[2]) * z + c[3]) * z + c[4]) * z + c[5]) * z + c[6]) * z + c[7]


@njit(cache=True, fastmath=True, inline="always")
def _horner8(c, z):
    """Degree 8, unrolled."""
    return (((((((c[0] * z + c[1]) * z + c[2]) * z + c[3]) * z + c[4]) * z + c[5]) * z + c[6]) * z
            + c[7]) * z + c[8]


@njit(cache=True, fastmath=True, inline="always")
def decode(level, zb, za, dc):
    """sRGB level (0-255) -> linear 0..1 (the polynomial's z = level za + zb: one operation)."""
    v = np.float32(level)
    curve = _horner(dc, v * za + zb)
    u = v * np.float32(1.0 / 255.0)
    return u * np.float32(1.0 / 12.92) if u <= np.float32(0.04045) else curve


@njit(cache=True, fastmath=True, inline="always")
def encode(x, ec):
    """Linear x -> sRGB level + 1/2, clipped to 0..255 (its floor is the rounded level).
    :func:`_sensor_row` writes the same out, without the clips that cannot act there."""
    x = min(max(x, np.float32(0.0)), np.float32(1.0))
    curve = _horner8(ec, np.sqrt(x))
    v = x * np.float32(255.0 * 12.92) + np.float32(0.5) if x <= np.float32(0.0031308) else curve
    return min(v, np.float32(255.0))


# the highest level + 1/2 the encode gives: below 256, so a truncation is the clip
ENCODE_MAX = float(np.polyval(_ENC.astype(np.float64), np.linspace(0.0031308 ** 0.5, 1.0, 20001)).max())

_CURVES = (np.float32(-_DEC[0] / _DEC[1]), np.float32(1.0 / (255.0 * _DEC[1])), _DEC[2], _ENC)  # zb, za, dc, ec


def curves() -> tuple:
    """The polynomial sRGB curves' constants, as :func:`expose` takes them."""
    return _CURVES


BANK_SIZE = 1 << 18  # standard normals (1 MB, so it stays in the core's cache): a frame reads
# 921,600 of them, a row's 1,920 from a random place (262,144 places, a row's worth apart ~136)
_bank: np.ndarray | None = None


def noise_bank() -> np.ndarray:
    """The process's bank of standard normals (float32, fixed seed: the same in every process)."""
    global _bank
    if _bank is None:
        _bank = np.random.default_rng(20261215).standard_normal(BANK_SIZE, dtype=np.float32)
    return _bank


@njit(cache=True)
def _splitmix(z):
    z = (z + np.uint64(0x9E3779B97F4A7C15)) & np.uint64(0xFFFFFFFFFFFFFFFF)
    z = ((z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)) & np.uint64(0xFFFFFFFFFFFFFFFF)
    z = ((z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)) & np.uint64(0xFFFFFFFFFFFFFFFF)
    return z ^ (z >> np.uint64(31))


@njit(cache=True)
def _bank_row(bank, seed, y, n):
    """``n`` consecutive normals of the bank from a place drawn by (seed, row)."""
    start = int(_splitmix(np.uint64(seed) * np.uint64(1000003) + np.uint64(y)) % np.uint64(bank.shape[0] - n))
    return bank[start:start + n]


@njit(cache=True, fastmath=True)
def add_noise(img, bank, seed, sigma):
    """``img`` (uint8, H x 3W) plus Gaussian noise of ``sigma`` levels, rounded and saturated, in place."""
    sg = np.float32(sigma)
    for y in range(img.shape[0]):
        noise = _bank_row(bank, seed, y, img.shape[1])
        row = img[y]
        for i in range(img.shape[1]):
            v = np.float32(row[i]) + sg * noise[i] + np.float32(0.5)
            row[i] = np.uint8(min(max(v, np.float32(0.0)), np.float32(255.0)))


@njit(cache=True, fastmath=True, inline="always")
def _smooth_fade(t, fade):
    """The shadow's light factor at edge coordinate ``t`` (clipped to 0..1, smoothstep)."""
    t = min(max(t, np.float32(0.0)), np.float32(1.0))
    return np.float32(1.0) - fade * (t * t * (np.float32(3.0) - np.float32(2.0) * t))


@njit(cache=True, fastmath=True)
def _linear_row(img, y, cur, lut, shadow, blob, alpha, ax, ay, row):
    """Row ``y`` of the scene in linear light times the gains, plus the highlight: into ``row`` (3W, BGR BGR ..).

    ``lut``: the frame's per-column constants (:func:`_columns`), so that this is one flat,
    vectorised loop over the row's 3W values."""
    H, W = img.shape[0], img.shape[1] // 3
    zb, za, dc = cur[0], cur[1], cur[2]
    cy = np.float32(0.5 * (H - 1))
    k = lut[3, 0]
    base = np.float32(1.0) - k * np.float32((y - cy) * (y - cy))
    cg3, vx3, xs3 = lut[0], lut[1], lut[2]
    src = img[y]
    n3 = src.shape[0]
    one = np.float32(1.0)
    if shadow[0] < 1.0:
        fade = np.float32(1.0 - shadow[0])
        ca = np.float32(shadow[1] / shadow[3])
        t0 = np.float32(0.5 + ((0 - shadow[4]) * shadow[1] + (y - shadow[5]) * shadow[2]) / shadow[3])
        # t = t0 + x ca is 0 or 1 but between x = -t0 / ca and (1 - t0) / ca (+- a pixel): the
        # smoothstep only there, a constant factor on either side
        lo, hi = W, W
        if abs(ca) > 1e-9:
            xa, xb = -t0 / ca, (one - t0) / ca
            lo = min(max(int(math.floor(min(xa, xb))) - 1, 0), W)
            hi = min(max(int(math.ceil(max(xa, xb))) + 2, lo), W)
        f = _smooth_fade(t0, fade)
        for i in range(3 * lo):
            row[i] = decode(src[i], zb, za, dc) * ((base * cg3[i] - vx3[i]) * f)
        f = _smooth_fade(t0 + np.float32(W - 1) * ca, fade)
        s2, r2, c2, v2 = src[3 * hi:], row[3 * hi:], cg3[3 * hi:], vx3[3 * hi:]  # views: indices from 0
        for i in range(n3 - 3 * hi):
            r2[i] = decode(s2[i], zb, za, dc) * ((base * c2[i] - v2[i]) * f)
        s2, r2, c2, v2, x2 = src[3 * lo:3 * hi], row[3 * lo:], cg3[3 * lo:], vx3[3 * lo:], xs3[3 * lo:]
        for i in range(s2.shape[0]):
            r2[i] = decode(s2[i], zb, za, dc) * ((base * c2[i] - v2[i]) * _smooth_fade(t0 + x2[i] * ca, fade))
    else:
        for i in range(n3):
            row[i] = decode(src[i], zb, za, dc) * (base * cg3[i] - vx3[i])
    amp = blob[0]
    if amp > 0.0:  # a Gaussian highlight times the print's coverage, inside its +-3 sigma box
        bx, by, sig = blob[1], blob[2], blob[3]
        r = int(3 * sig) + 1
        if int(by) - r <= y < int(by) + r + 1:
            kb = 1.0 / (2.0 * sig * sig)
            ey = (y - by) * (y - by)
            ya = y - ay
            if 0 <= ya < alpha.shape[0]:
                for x in range(max(0, int(bx) - r), min(W, int(bx) + r + 1)):
                    xa = x - ax
                    if 0 <= xa < alpha.shape[1]:
                        v = np.float32(amp * math.exp(-((x - bx) * (x - bx) + ey) * kb) * alpha[ya, xa])
                        row[3 * x] += v
                        row[3 * x + 1] += v
                        row[3 * x + 2] += v


@njit(cache=True)
def _edge(i, n, reflect):
    """Index ``i`` folded into 0..n-1: BORDER_REFLECT_101 or BORDER_REPLICATE."""
    if not reflect:
        return min(max(i, 0), n - 1)
    if n == 1:
        return 0
    while i < 0 or i >= n:
        i = -i if i < 0 else 2 * n - 2 - i
    return i


@njit(cache=True, fastmath=True)
def _hfilter_row(src, dst, taps, reflect):
    """A horizontal filter (correlation with ``taps``, odd length) of one BGR row (3W values).

    Up to 7 taps, each output is summed in registers; longer, tap by tap."""
    W = src.shape[0] // 3
    r = taps.shape[0] // 2
    lo, hi = min(r, W), max(W - r, min(r, W))
    if r == 0:
        for i in range(src.shape[0]):
            dst[i] = taps[0] * src[i]
        return
    if taps.shape[0] <= 7:
        t = taps
        n = 3 * (hi - lo)
        d = dst[3 * lo:3 * hi]
        b = 3 * lo
        if r == 1:
            t0, t1, t2 = t[0], t[1], t[2]
            s0, s1, s2 = src[b - 3:], src[b:], src[b + 3:]
            for i in range(n):  # views, so that no index is negative (numba would wrap it)
                d[i] = t0 * s0[i] + t1 * s1[i] + t2 * s2[i]
        elif r == 2:
            t0, t1, t2, t3, t4 = t[0], t[1], t[2], t[3], t[4]
            s0, s1, s2, s3, s4 = src[b - 6:], src[b - 3:], src[b:], src[b + 3:], src[b + 6:]
            for i in range(n):
                d[i] = t0 * s0[i] + t1 * s1[i] + t2 * s2[i] + t3 * s3[i] + t4 * s4[i]
        else:
            t0, t1, t2, t3, t4, t5, t6 = t[0], t[1], t[2], t[3], t[4], t[5], t[6]
            s0, s1, s2, s3 = src[b - 9:], src[b - 6:], src[b - 3:], src[b:]
            s4, s5, s6 = src[b + 3:], src[b + 6:], src[b + 9:]
            for i in range(n):
                d[i] = t0 * s0[i] + t1 * s1[i] + t2 * s2[i] + t3 * s3[i] + t4 * s4[i] + t5 * s5[i] + t6 * s6[i]
    else:
        n = 3 * (hi - lo)
        d = dst[3 * lo:3 * hi]
        d[:] = 0.0
        for j in range(taps.shape[0]):  # taps outermost, views so every index is >= 0
            tj = taps[j]
            s = src[3 * (lo + j - r):3 * (lo + j - r) + n]
            for i in range(n):
                d[i] += tj * s[i]
    for x in range(lo):
        _hfilter_px(src, dst, taps, x, W, r, reflect)
    for x in range(hi, W):
        _hfilter_px(src, dst, taps, x, W, r, reflect)


@njit(cache=True, fastmath=True)
def _two_pass_px(src, dst, box, taps, x, W):
    """Column ``x`` of the box (BORDER_REPLICATE) then the Gaussian (BORDER_REFLECT_101), exactly
    as two passes would give it: for the columns where one combined kernel's border rule differs."""
    rb, rg = box.shape[0] // 2, taps.shape[0] // 2
    for c in range(3):
        s = np.float32(0.0)
        for j in range(-rg, rg + 1):
            xb = _edge(x + j, W, True)
            v = np.float32(0.0)
            for i in range(-rb, rb + 1):
                v += box[i + rb] * src[3 * _edge(xb + i, W, False) + c]
            s += taps[j + rg] * v
        dst[3 * x + c] = s


@njit(cache=True, fastmath=True)
def _vfilter_row(ring, y, taps, H, out):
    """Row ``y`` of the vertical filter (``taps``, odd length <= 7, BORDER_REFLECT_101) of the
    horizontally filtered rows y - r .. y + r, held in ``ring`` (row i in slot i % len(ring))."""
    r, k = taps.shape[0] // 2, ring.shape[0]
    n = out.shape[0]
    if r == 1:
        t0, t1, t2 = taps[0], taps[1], taps[2]
        r0, r1, r2 = ring[_edge(y - 1, H, True) % k], ring[y % k], ring[_edge(y + 1, H, True) % k]
        for i in range(n):
            out[i] = t0 * r0[i] + t1 * r1[i] + t2 * r2[i]
    elif r == 2:
        t0, t1, t2, t3, t4 = taps[0], taps[1], taps[2], taps[3], taps[4]
        r0, r1 = ring[_edge(y - 2, H, True) % k], ring[_edge(y - 1, H, True) % k]
        r2, r3, r4 = ring[y % k], ring[_edge(y + 1, H, True) % k], ring[_edge(y + 2, H, True) % k]
        for i in range(n):
            out[i] = t0 * r0[i] + t1 * r1[i] + t2 * r2[i] + t3 * r3[i] + t4 * r4[i]
    else:
        t0, t1, t2, t3, t4, t5, t6 = taps[0], taps[1], taps[2], taps[3], taps[4], taps[5], taps[6]
        r0, r1, r2 = ring[_edge(y - 3, H, True) % k], ring[_edge(y - 2, H, True) % k], ring[_edge(y - 1, H, True) % k]
        r3, r4, r5 = ring[y % k], ring[_edge(y + 1, H, True) % k], ring[_edge(y + 2, H, True) % k]
        r6 = ring[_edge(y + 3, H, True) % k]
        for i in range(n):
            out[i] = t0 * r0[i] + t1 * r1[i] + t2 * r2[i] + t3 * r3[i] + t4 * r4[i] + t5 * r5[i] + t6 * r6[i]


@njit(cache=True, fastmath=True)
def _hfilter_px(src, dst, taps, x, W, r, reflect):
    for c in range(3):
        s = np.float32(0.0)
        for j in range(-r, r + 1):
            s += taps[j + r] * src[3 * _edge(x + j, W, reflect) + c]
        dst[3 * x + c] = s


@njit(cache=True, fastmath=True)
def _sensor_row(lin, out, y, bank, seed, inv_full_well, read_var, cur):
    """Clip, add shot + read noise (sd = sqrt(x / full well + read^2)), encode to sRGB uint8.

    Written out (not through :func:`encode`) with the coefficients in locals, and the uint8
    store in a loop of its own: in this form the compiler vectorises both loops (through the
    call, or with the store in the same loop, it did not, and this was most of the frame's time).
    ``lin`` is never negative (gains and taps are not), and the curve stays below 256
    (:data:`ENCODE_MAX`), so only the noisy value is clipped."""
    n3 = lin.shape[0]
    ec = cur[3]
    c0, c1, c2, c3, c4, c5, c6, c7, c8 = ec[0], ec[1], ec[2], ec[3], ec[4], ec[5], ec[6], ec[7], ec[8]
    noise = _bank_row(bank, seed, y, n3)
    o = out[y]
    ifw, rv = np.float32(inv_full_well), np.float32(read_var)
    zero, one = np.float32(0.0), np.float32(1.0)
    for i in range(n3):
        v = min(lin[i], one)  # lin >= 0: every gain and filter tap is
        v += noise[i] * np.sqrt(v * ifw + rv)
        x = min(max(v, zero), one)
        z = np.sqrt(x)
        curve = (((((((c0 * z + c1) * z + c2) * z + c3) * z + c4) * z + c5) * z + c6) * z + c7) * z + c8
        # level + 1/2: 0.5 .. ENCODE_MAX (below 256), so the truncation below is the clip
        lin[i] = x * np.float32(255.0 * 12.92) + np.float32(0.5) if x <= np.float32(0.0031308) else curve
    for i in range(n3):
        o[i] = np.uint8(np.int32(lin[i]))


@njit(cache=True)
def _columns(W, H, cg, vig):
    """Per value of a row (3W, BGR BGR ..): the channel gain, the vignetting's column term
    (gain x k x dx^2) and the column x; row 3 holds k (vignetting / corner radius^2)."""
    cx, cy = 0.5 * (W - 1), 0.5 * (H - 1)
    k = vig / (cx * cx + cy * cy)
    lut = np.zeros((4, 3 * W), np.float32)
    for x in range(W):
        dx2 = (x - cx) * (x - cx)
        for c in range(3):
            lut[0, 3 * x + c] = cg[c]
            lut[1, 3 * x + c] = cg[c] * k * dx2
            lut[2, 3 * x + c] = x
    lut[3, 0] = k
    return lut


@njit(cache=True)
def expose(img, cur, cg, vig, shadow, blob, alpha, ax, ay, box, taps, bank, seed, inv_full_well, read_var):
    """The camera's uint8 frame of the uint8 scene ``img`` (H x 3W, see the module docstring).

    ``cur``: :func:`curves`; ``shadow``: depth (1 = none), cos, sin, width, centre x, y; ``blob``:
    amplitude (0 = none), x, y, sigma; ``alpha``: the print's coverage with its corner at (ax, ay);
    ``box``: the motion blur's taps, ``taps`` the defocus kernel's (length 1 = none)."""
    H, W3 = img.shape[0], img.shape[1]
    out = np.empty((H, W3), np.uint8)
    a = np.empty(W3, np.float32)
    b = np.empty(W3, np.float32)
    blur = box.shape[0] > 1
    lut = _columns(W3 // 3, H, cg, vig)
    if taps.shape[0] == 1:
        for y in range(H):
            _linear_row(img, y, cur, lut, shadow, blob, alpha, ax, ay, a)
            if blur:
                _hfilter_row(a, b, box, False)
                _sensor_row(b, out, y, bank, seed, inv_full_well, read_var, cur)
            else:
                _sensor_row(a, out, y, bank, seed, inv_full_well, read_var, cur)
        return out
    # defocus: the last 2r+1 rows filtered horizontally, in a ring, for the vertical pass
    r = taps.shape[0] // 2
    k = 2 * r + 1
    ring = np.empty((k, W3), np.float32)
    # a short blur and the defocus as one horizontal kernel (one pass), the frame's outer
    # columns, where their border rules differ, done two-pass (:func:`_two_pass_px`)
    both = np.zeros(box.shape[0] + taps.shape[0] - 1, np.float32)
    for i in range(box.shape[0]):
        for j in range(taps.shape[0]):
            both[i + j] += box[i] * taps[j]
    one = blur and both.shape[0] <= 7
    rt = both.shape[0] // 2
    done = 0  # rows in the ring so far
    for y in range(H):
        while done <= min(H - 1, y + r):
            _linear_row(img, done, cur, lut, shadow, blob, alpha, ax, ay, a)
            if one:
                dst = ring[done % k]
                _hfilter_row(a, dst, both, True)
                for x in range(min(rt, W3 // 3)):
                    _two_pass_px(a, dst, box, taps, x, W3 // 3)
                for x in range(max(rt, W3 // 3 - rt), W3 // 3):
                    _two_pass_px(a, dst, box, taps, x, W3 // 3)
            elif blur:
                _hfilter_row(a, b, box, False)
                _hfilter_row(b, ring[done % k], taps, True)
            else:
                _hfilter_row(a, ring[done % k], taps, True)
            done += 1
        if k <= 7:  # summed in registers
            _vfilter_row(ring, y, taps, H, a)
        else:
            a[:] = 0.0
            for j in range(-r, r + 1):
                t = taps[j + r]
                src = ring[_edge(y + j, H, True) % k]
                for i in range(W3):
                    a[i] += t * src[i]
        _sensor_row(a, out, y, bank, seed, inv_full_well, read_var, cur)
    return out

"""Exact anti-aliased polygon coverage for the renderer, compiled with numba.

Each pixel gets the exact area of each polygon inside its square (pixel ``i``
spans [i, i+1) in the box coordinates used here), by the signed-area
accumulation of font rasterisers (font-rs): every edge adds, row by row, the
area it leaves to its right into an accumulation buffer, and a running sum along
each row turns that into coverage.  Weighting each polygon's edges by
(1, b, g, r) gives the coverage and the premultiplied colour in the same pass;
the sum is exact as long as the polygons do not overlap, so polygons of a far
panel are first cut by the near panel's convex hull (:func:`subtract_convex`):
a pixel shared by two abutting polygons then holds both colours in proportion
to their areas with no background leaking in (what over-compositing each
polygon by its coverage would do).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _clip_halfplane(poly, a, b, c):
    """The part of ``poly`` (n x 2) where a*x + b*y + c >= 0 (Sutherland-Hodgman)."""
    n = poly.shape[0]
    out = np.empty((2 * n + 2, 2))
    m = 0
    for i in range(n):
        px, py = poly[i, 0], poly[i, 1]
        j = i + 1 if i + 1 < n else 0
        qx, qy = poly[j, 0], poly[j, 1]
        dp = a * px + b * py + c
        dq = a * qx + b * qy + c
        if dp >= 0:
            out[m, 0], out[m, 1] = px, py
            m += 1
        if (dp >= 0) != (dq >= 0):
            t = dp / (dp - dq)
            out[m, 0], out[m, 1] = px + t * (qx - px), py + t * (qy - py)
            m += 1
    return out[:m]


@njit(cache=True)
def _line(acc, x0, y0, x1, y1, w0, w1, w2, w3):
    """Add one edge's signed area (weighted by w0..w3) to ``acc`` (H x W+2 x 4); 0 <= x <= W."""
    if abs(y1 - y0) < 1e-12:
        return
    H = acc.shape[0]
    if y0 < y1:
        sgn = 1.0
    else:
        sgn = -1.0
        x0, y0, x1, y1 = x1, y1, x0, y0
    dxdy = (x1 - x0) / (y1 - y0)
    x = x0
    ys = int(math.floor(y0))
    if y0 < 0.0:
        x -= y0 * dxdy
        ys = 0
    ye = min(H, int(math.ceil(y1)))
    for y in range(ys, ye):
        dy = min(y + 1.0, y1) - max(float(y), y0)
        xn = x + dxdy * dy
        d = dy * sgn
        if x < xn:
            xa, xb = x, xn
        else:
            xa, xb = xn, x
        xaf = math.floor(xa)
        xai = int(xaf)
        xbc = math.ceil(xb)
        xbi = int(xbc)
        if xbi <= xai + 1:
            xmf = 0.5 * (x + xn) - xaf
            v0, v1 = d - d * xmf, d * xmf
            acc[y, xai, 0] += v0 * w0
            acc[y, xai, 1] += v0 * w1
            acc[y, xai, 2] += v0 * w2
            acc[y, xai, 3] += v0 * w3
            acc[y, xai + 1, 0] += v1 * w0
            acc[y, xai + 1, 1] += v1 * w1
            acc[y, xai + 1, 2] += v1 * w2
            acc[y, xai + 1, 3] += v1 * w3
        else:
            s = 1.0 / (xb - xa)
            x0f = xa - xaf
            a0 = 0.5 * s * (1.0 - x0f) * (1.0 - x0f)
            x1f = xb - xbc + 1.0
            am = 0.5 * s * x1f * x1f
            _add(acc, y, xai, d * a0, w0, w1, w2, w3)
            if xbi == xai + 2:
                _add(acc, y, xai + 1, d * (1.0 - a0 - am), w0, w1, w2, w3)
            else:
                a1 = s * (1.5 - x0f)
                _add(acc, y, xai + 1, d * (a1 - a0), w0, w1, w2, w3)
                for xi in range(xai + 2, xbi - 1):
                    _add(acc, y, xi, d * s, w0, w1, w2, w3)
                a2 = a1 + (xbi - xai - 3) * s
                _add(acc, y, xbi - 1, d * (1.0 - a2 - am), w0, w1, w2, w3)
            _add(acc, y, xbi, d * am, w0, w1, w2, w3)
        x = xn


@njit(cache=True)
def _add(acc, y, x, v, w0, w1, w2, w3):
    acc[y, x, 0] += v * w0
    acc[y, x, 1] += v * w1
    acc[y, x, 2] += v * w2
    acc[y, x, 3] += v * w3


@njit(cache=True)
def _signed_area2(poly):
    n = poly.shape[0]
    s = 0.0
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        s += poly[i, 0] * poly[j, 1] - poly[j, 0] * poly[i, 1]
    return s


@njit(cache=True)
def _accumulate(acc, poly, W, w1, w2, w3):
    """One polygon (box coordinates), clipped to 0 <= x <= W, weighted (1, w1, w2, w3)."""
    p = _clip_halfplane(poly, 1.0, 0.0, 0.0)
    if p.shape[0] >= 3:
        p = _clip_halfplane(p, -1.0, 0.0, float(W))
    n = p.shape[0]
    if n < 3:
        return
    sgn = 1.0 if _signed_area2(p) < 0 else -1.0  # coverage comes out positive whatever the orientation
    for i in range(n):
        j = i + 1 if i + 1 < n else 0
        _line(acc, p[i, 0], p[i, 1], p[j, 0], p[j, 1], sgn, sgn * w1, sgn * w2, sgn * w3)


@njit(cache=True)
def coverage(pts, starts, colours, far, hull, H, W):
    """The accumulation buffer (H x W+2 x 4: a, b, g, r) of polygons in box coordinates: its running
    sum along a row is each pixel's coverage and premultiplied colour (:func:`composite`).

    ``pts`` (N x 2): the polygons' vertices one after another, polygon k at
    ``pts[starts[k]:starts[k + 1]]``, colour ``colours[k]`` (b, g, r); polygons with
    ``far[k]`` lie behind the convex polygon ``hull`` (M x 2, M = 0: none) and are cut by it."""
    acc = np.zeros((H, W + 2, 4), np.float32)
    m = hull.shape[0]
    hull_area2 = _signed_area2(hull) if m >= 3 else 0.0
    for k in range(starts.shape[0] - 1):
        poly = pts[starts[k]:starts[k + 1]]
        c = colours[k]
        if far[k] and abs(hull_area2) > 1e-9:
            # poly minus hull = sum over hull edges e_i of poly inside e_1..e_{i-1}, outside e_i
            o = 1.0 if hull_area2 > 0 else -1.0
            rest = poly
            for i in range(m):
                j = i + 1 if i + 1 < m else 0
                ex, ey = hull[j, 0] - hull[i, 0], hull[j, 1] - hull[i, 1]
                # inside (left of a counter-clockwise edge in these y-down coordinates, o = +1)
                a, b = -ey * o, ex * o
                cc = -(a * hull[i, 0] + b * hull[i, 1])
                outside = _clip_halfplane(rest, -a, -b, -cc)
                if outside.shape[0] >= 3:
                    _accumulate(acc, outside, W, c[0], c[1], c[2])
                rest = _clip_halfplane(rest, a, b, cc)
                if rest.shape[0] < 3:
                    break
        else:
            _accumulate(acc, poly, W, c[0], c[1], c[2])
    return acc


@njit(cache=True)
def composite(img, acc, x0, y0):
    """Paint the layer of :func:`coverage` over ``img`` at (x0, y0), in place: each row's running sums
    of ``acc`` are the coverage a and premultiplied b, g, r, so a pixel is img * (1 - a) + (b, g, r).
    Returns the coverage (H x W float32, the layer's box)."""
    H, W = acc.shape[0], acc.shape[1] - 2
    alpha = np.empty((H, W), np.float32)
    for y in range(H):
        s0 = s1 = s2 = s3 = 0.0
        for x in range(W):
            s0 += acc[y, x, 0]
            s1 += acc[y, x, 1]
            s2 += acc[y, x, 2]
            s3 += acc[y, x, 3]
            a = min(max(s0, 0.0), 1.0)
            alpha[y, x] = a
            if a <= 0.0:
                continue
            k = 1.0 - a
            px = img[y0 + y, x0 + x]
            px[0] = np.uint8(min(max(px[0] * k + s1 + 0.5, 0.0), 255.0))
            px[1] = np.uint8(min(max(px[1] * k + s2 + 0.5, 0.0), 255.0))
            px[2] = np.uint8(min(max(px[2] * k + s3 + 0.5, 0.0), 255.0))
    return alpha

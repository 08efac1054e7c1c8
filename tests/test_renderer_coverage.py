"""The renderer's anti-aliasing is the exact area of each polygon in each pixel."""

import math

import numpy as np
import pytest

from vdock.benchmark import Marker
from vdock.geometry import CameraPose, project_ground_point
from vdock.sim.raster import coverage
from vdock.sim.renderer import Renderer


def _clip(poly, keep):
    """Sutherland-Hodgman against one half-plane ``keep(p) >= 0`` (plain Python, for the reference)."""
    out = []
    for i in range(len(poly)):
        p, q = poly[i], poly[(i + 1) % len(poly)]
        dp, dq = keep(p), keep(q)
        if dp >= 0:
            out.append(p)
        if (dp >= 0) != (dq >= 0):
            t = dp / (dp - dq)
            out.append(p + t * (q - p))
    return out


def _area(poly):
    if len(poly) < 3:
        return 0.0
    p = np.array(poly)
    return 0.5 * abs(float(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])))


def _pixel_areas(poly, h, w):
    """Exact area of a convex polygon in each pixel square [x, x+1] x [y, y+1]."""
    out = np.zeros((h, w))
    for y in range(h):
        for x in range(w):
            p = [np.asarray(v, float) for v in poly]
            for keep in (lambda v: v[0] - x, lambda v: x + 1 - v[0], lambda v: v[1] - y, lambda v: y + 1 - v[1]):
                p = _clip(p, keep)
                if not p:
                    break
            out[y, x] = _area(p)
    return out


def _raster(polys, colours, far=None, hull=None, h=12, w=12):
    pts = np.concatenate(polys)
    starts = np.cumsum([0] + [len(p) for p in polys]).astype(np.int64)
    far = np.zeros(len(polys), bool) if far is None else np.array(far)
    hull = np.zeros((0, 2)) if hull is None else np.asarray(hull, float)
    acc = coverage(pts, starts, np.array(colours, float), far, hull, h, w)
    return np.cumsum(acc.astype(np.float64), axis=1)[:, :w]  # the running sums: coverage, premultiplied colour


@pytest.mark.parametrize("seed", range(6))
def test_pixel_coverage_is_the_exact_area(seed):
    """Random convex quads, either orientation, partly outside the box: every pixel's coverage is
    its exact area of the polygon (a 1/64 supersample was the old renderer's resolution)."""
    rng = np.random.default_rng(seed)
    ang = np.sort(rng.uniform(0, 2 * math.pi, 4))
    quad = np.stack([6 + 5.5 * np.cos(ang), 6 + 4.5 * np.sin(ang)], axis=1) + rng.uniform(-2, 2, 2)
    if seed % 2:
        quad = quad[::-1].copy()
    cov = _raster([quad], [[10.0, 20.0, 30.0]])
    ref = _pixel_areas(quad, 12, 12)
    assert np.abs(cov[:, :, 0] - ref).max() < 1e-5
    assert np.abs(cov[:, :, 3] - 30.0 * ref).max() < 1e-3  # premultiplied colour


def test_abutting_polygons_share_a_pixel_by_area():
    """Two quads meeting along a slanted line inside pixels: full coverage across the seam, no
    background leaking in, each colour in proportion to its area (over-compositing each quad by
    its own coverage would leave a*(1-a) of background on the seam)."""
    a = np.array([[1.0, 1.0], [5.3, 1.0], [6.7, 9.0], [1.0, 9.0]])
    b = np.array([[5.3, 1.0], [10.0, 1.0], [10.0, 9.0], [6.7, 9.0]])
    cov = _raster([a, b], [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    assert np.abs(cov[2:8, 2:9, 0] - 1.0).max() < 1e-6
    assert np.abs(cov[:, :, 1] - _pixel_areas(a, 12, 12)).max() < 1e-5
    assert np.abs(cov[:, :, 2] - _pixel_areas(b, 12, 12)).max() < 1e-5


def test_near_polygon_hides_the_far_one():
    far = np.array([[1.0, 1.0], [8.0, 1.0], [8.0, 8.0], [1.0, 8.0]])
    near = np.array([[4.4, 3.2], [11.0, 4.1], [10.2, 11.0], [3.7, 10.0]])
    cov = _raster([far, near], [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], far=[True, False], hull=near)
    a_far, a_near = _pixel_areas(far, 12, 12), _pixel_areas(near, 12, 12)
    # union of the two, the near one whole, the far one only where the near one is not
    assert np.abs(cov[:, :, 2] - a_near).max() < 1e-5
    assert cov[:, :, 0].max() < 1.0 + 1e-6
    assert cov[:, :, 1].sum() == pytest.approx(a_far.sum() - _area(_clip_convex(far, near)), abs=1e-4)


def _clip_convex(poly, window):
    """poly inside the convex ``window`` (counter-clockwise or not)."""
    w = np.asarray(window, float)
    o = 1.0 if np.sum(w[:, 0] * np.roll(w[:, 1], -1) - np.roll(w[:, 0], -1) * w[:, 1]) > 0 else -1.0
    p = [np.asarray(v, float) for v in poly]
    for i in range(len(w)):
        a, b = w[i], w[(i + 1) % len(w)]
        p = _clip(p, lambda v, a=a, b=b: o * ((b[0] - a[0]) * (v[1] - a[1]) - (b[1] - a[1]) * (v[0] - a[0])))
    return p


def test_marker_extent_lands_on_the_camera_model(cfg):
    """The panel's top and bottom edges in a column, read from the coverage (pixel v spans v - 0.5 to
    v + 0.5, so the coverage above a row V inside the panel is V + 0.5 - top), are the projected
    edges (eq. (5), straight lines between the projected corners) to within 0.05 px."""
    r = Renderer(cfg, seed=0, clutter=0)
    b = cfg.benchmark
    z_top, z_bot = b.height_cm + b.top_band_cm, b.height_cm - b.border_cm - b.bottom_band_cm
    marker = Marker.of(b)
    cam = cfg.camera
    for x, y in ((0.0, -120.0), (9.0, -75.0), (-20.0, -210.0)):
        h = math.atan2(-y, -x) + 0.04
        _, alpha = r.render_layers(x, y, h, 0.0)
        pose = CameraPose.of(x, y, h, 0.0, cam.height_cm)
        p = marker.left
        corners = {}
        for name, s in (("spine", 0.0), ("end", 0.6 * p.length_cm)):  # a point well inside the panel
            px, py = p.point(s)
            corners[name] = [project_ground_point(pose, px, py, z, cam.kx_px, cam.ky_px, cam.u0_px, cam.v0_px)[:2]
                             for z in (z_top, z_bot)]
        (ust, vst), (usb, vsb) = corners["spine"]
        (uet, vet), (ueb, veb) = corners["end"]
        cols = range(int(math.ceil(min(ust, uet))) + 2, int(math.floor(max(ust, uet))) - 2, 3)
        assert len(cols) >= 4
        for u in cols:
            top = vst + (u - ust) / (uet - ust) * (vet - vst)
            bottom = vsb + (u - usb) / (ueb - usb) * (veb - vsb)
            mid = int(round((top + bottom) / 2))
            assert mid + 0.5 - float(alpha[:mid + 1, u].sum()) == pytest.approx(top, abs=0.05)
            assert mid + 0.5 + float(alpha[mid + 1:, u].sum()) == pytest.approx(bottom, abs=0.05)


def test_no_background_at_the_spine_under_distortion(cfg):
    """Both faces in view under strong distortion: neither panel hides the other, so the pixels
    around B are fully covered (cutting the far panel by the near one's hull, which the curved
    edges make larger than the panel, took a strip of up to 0.2 px out of it 10 px from B)."""
    from vdock.sim.virtual_camera import VirtualCamera
    cfg.camera.distortion = [-0.3, 0.1, 0.001, -0.001, 0.0]
    x, y = 40, -120
    h = math.atan2(-y, -x) + 0.35
    _, alpha = Renderer(cfg, seed=7, clutter=0).render_layers(x, y, h, 0.0)
    t = VirtualCamera(cfg).observe(x, y, h, 0.0)
    v0, v1 = int(math.ceil(t.vertices["B"].v)) + 3, int(t.vertices["B"].v + t.dl) - 3
    u = int(round(t.u_B))
    assert v1 - v0 > 10
    assert alpha[v0:v1, u - 15:u + 16].min() > 1.0 - 1e-3  # up to 1e-4: chords of a curve that differ

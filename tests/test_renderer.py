import math

import cv2
import numpy as np
import pytest

from vdock.sim.renderer import Renderer
from vdock.sim.virtual_camera import VirtualCamera
from vdock.vision.edges import step_positions


def test_spine_edge_lands_on_the_camera_model(cfg):
    """The red/blue boundary of the clean render sits where eq. (5) puts B (subpixel)."""
    r = Renderer(cfg, seed=3)
    for x, y in ((0.0, -40.0), (7.3, -90.0), (-12.0, -150.0)):
        h = math.atan2(-y, -x) + 0.05
        img = r.render_clean(x, y, h, 0.0)
        t = VirtualCamera(cfg).observe(x, y, h, 0.0)
        row = int(round(t.vertices["B"].v + 0.5 * t.dl))
        c0 = int(round(t.u_B)) - 4
        prof = img[row, c0:c0 + 9].astype(np.float32) @ np.array([-1.0, 0.0, 1.0], np.float32)  # R - B
        e = step_positions(prof[None, :], c0)[0]
        assert e == pytest.approx(t.u_B, abs=0.1)


@pytest.mark.parametrize("length", [2.0, 2.5, 3.0, 4.0])
def test_motion_blur_moves_no_edge(cfg, length):
    """The blur box is centred: an even box of whole taps used to move every edge half a pixel
    while the ground truth stayed put (a quarter of the detector's u_B tail was this)."""
    from vdock.sim.nuisance import Nuisance
    r = Renderer(cfg, seed=3)
    x, y = 7.3, -90.0
    h = math.atan2(-y, -x) + 0.05
    t = VirtualCamera(cfg).observe(x, y, h, 0.0)
    img = Nuisance(motion_blur_px=length).apply(r.render_clean(x, y, h, 0.0))
    row = int(round(t.vertices["B"].v + 0.5 * t.dl))
    c0 = int(round(t.u_B)) - 5
    prof = img[row, c0:c0 + 11].astype(np.float32) @ np.array([-1.0, 0.0, 1.0], np.float32)  # R - B
    assert step_positions(prof[None, :], c0)[0] == pytest.approx(t.u_B, abs=0.1)


def test_hidden_faces(cfg):
    """From S1 the left panel's face (red, green) is hidden; from S2 the right one (blue, yellow)."""
    r = Renderer(cfg, seed=0, clutter=0)

    def has(img, bgr):
        return bool(np.any(np.all(np.abs(img.astype(int) - np.array(bgr)) < 12, axis=2)))

    red, blue = (30, 30, 220), (200, 60, 30)
    img1 = r.render_clean(150, -60, math.atan2(60, -150), 0)
    assert has(img1, blue) and not has(img1, red)
    img2 = r.render_clean(-150, -60, math.atan2(60, 150), 0)
    assert has(img2, red) and not has(img2, blue)


def test_distortion_moves_points_and_nuisances_are_seeded(cfg):
    from vdock.sim.nuisance import Nuisance
    a = Renderer(cfg, seed=1).render(60, -120, math.atan2(120, -60) + 0.3, 0, Nuisance(noise_sigma=3, seed=5))
    b = Renderer(cfg, seed=1).render(60, -120, math.atan2(120, -60) + 0.3, 0, Nuisance(noise_sigma=3, seed=5))
    assert np.array_equal(a, b)
    cfg.camera.distortion = [-0.3, 0.1, 0.0, 0.0, 0.0]
    c = Renderer(cfg, seed=1).render(60, -120, math.atan2(120, -60) + 0.3, 0, Nuisance(noise_sigma=3, seed=5))
    assert not np.array_equal(a, c)


def test_writes_png_and_jpeg(cfg, tmp_path):
    img = Renderer(cfg).render(0, -60, math.pi / 2, 0)
    for ext in ("png", "jpg"):
        p = tmp_path / f"v.{ext}"
        assert cv2.imwrite(str(p), img)
        assert cv2.imread(str(p)).shape == (480, 640, 3)


def test_a_renderer_loads_its_raster_kernels_when_made():
    """Not when the marker first comes into view mid-run, where a Ctrl-C landing inside numba's
    loading crashed `vdock sim` (SIGSEGV) once; in a fresh process, where nothing loaded them."""
    from clitools import fresh_python
    code = ("from vdock.sim import raster\n"
            "from vdock.sim.renderer import Renderer\n"
            "from vdock.config import Config\n"
            "assert not raster.coverage.signatures and not raster.composite.signatures\n"
            "Renderer(Config())\n"
            "assert raster.coverage.signatures and raster.composite.signatures\n")
    r = fresh_python(code, timeout=120)
    assert r.returncode == 0, r.stderr

import math

import pytest

from vdock.benchmark import Marker
from vdock.control.side import v_side
from vdock.sim.virtual_camera import VirtualCamera


def test_front_at_40cm(cfg):
    f = VirtualCamera(cfg).observe(0, -40, math.pi / 2, 0)
    assert f.B_f and f.u_B == pytest.approx(320) and f.dl == pytest.approx(86.6)
    assert f.u_L is not None and f.u_R is not None
    assert (f.u_L + f.u_R) / 2 == pytest.approx(320)
    assert f.u_L < 320 < f.u_R


def _aimed(vc, x, y):
    return vc.observe(x, y, math.atan2(-y, -x), 0)


def test_faces_hide_L_in_S1_and_R_in_S2(cfg):
    vc, m = VirtualCamera(cfg), Marker.of(cfg.benchmark)
    assert m.area(150, -60) == "S1" and m.area(-150, -60) == "S2" and m.area(10, -100) == "S3"
    f1 = _aimed(vc, 150, -60)
    assert f1.B_f and f1.u_L is None and f1.u_R is not None
    f2 = _aimed(vc, -150, -60)
    assert f2.B_f and f2.u_R is None and f2.u_L is not None
    # B seen over about +-135 deg around the normal: just in front of the panel planes on each side
    assert _aimed(vc, 100, 90).B_f and _aimed(vc, -100, 90).B_f
    assert not _aimed(vc, 0, 100).B_f  # behind the V: neither face


@pytest.mark.parametrize("x,sign", [(60, 1), (15, 1), (-15, -1), (-60, -1), (200, 1), (-200, -1)])
def test_v_side_sign(cfg, x, sign):
    f = _aimed(VirtualCamera(cfg), x, -60)
    assert v_side(f.u_L, f.u_B, f.u_R, cfg.camera.width_px, cfg.decision.c3_px) == sign


def test_v_side_zero_in_front(cfg):
    f = _aimed(VirtualCamera(cfg), 0.2, -40)
    assert v_side(f.u_L, f.u_B, f.u_R, cfg.camera.width_px, cfg.decision.c3_px) == 0


def test_b_lost_closer_than_20cm(cfg):
    vc = VirtualCamera(cfg)
    assert vc.observe(0, -21, math.pi / 2, 0).B_f
    assert not vc.observe(0, -19.5, math.pi / 2, 0).B_f
    # 7 cm above the camera leaves the top edge at 7 * ky / v0 = 20.2 cm
    assert 7 * cfg.camera.ky_px / cfg.camera.v0_px == pytest.approx(20.2, abs=0.05)


def test_field_of_view(cfg):
    vc = VirtualCamera(cfg)
    half = math.degrees(math.atan(320 / 692.8))
    assert vc.observe(0, -100, math.radians(90 + half - 1), 0).B_f
    assert not vc.observe(0, -100, math.radians(90 + half + 1), 0).B_f
    assert not vc.observe(0, -100, math.radians(-90), 0).B_f  # facing away


def test_dl_is_eq7(cfg):
    vc = VirtualCamera(cfg)
    for d in (30, 100, 380):
        assert vc.observe(0, -d, math.pi / 2, 0).dl == pytest.approx(692.8 * 5 / d)

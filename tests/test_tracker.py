import pytest

from vdock.features import Features
from vdock.vision.tracker import FeatureTracker


def _f(u, dl=40.0):
    return Features(True, u - 50, u, u + 50, dl)


def test_keeps_B_through_three_dropped_frames(cfg):
    tr = FeatureTracker(cfg)
    for k in range(10):
        out = tr.update(_f(300 + 2 * k), 0.1)
    for k in range(3):
        out = tr.update(Features.none(), 0.1)
        assert out.B_f and out.u_B == pytest.approx(320 + 2 * k, abs=1.5)  # predicted on
    out = tr.update(Features.none(), 0.1)
    assert not out.B_f  # the 4th miss: lost (max_missed = 3)


def test_lost_after_the_configured_count(cfg):
    cfg.tracker.max_missed = 1
    tr = FeatureTracker(cfg)
    tr.update(_f(320), 0.1)
    assert tr.update(Features.none(), 0.1).B_f
    assert not tr.update(Features.none(), 0.1).B_f


def test_rejects_a_50px_outlier(cfg):
    tr = FeatureTracker(cfg)
    for _ in range(10):
        tr.update(_f(320), 0.1)
    out = tr.update(_f(370), 0.1)
    assert out.B_f and abs(out.u_B - 320) < 2  # gated out
    out = tr.update(_f(320), 0.1)
    assert abs(out.u_B - 320) < 1


def test_a_persistent_jump_is_accepted(cfg):
    tr = FeatureTracker(cfg)
    for _ in range(10):
        tr.update(_f(320), 0.1)
    tr.update(_f(380), 0.1)
    out = tr.update(_f(380), 0.1)
    assert out.u_B == pytest.approx(380, abs=1)


def test_commanded_rate_predicts_the_shift(cfg):
    a, b = FeatureTracker(cfg), FeatureTracker(cfg)
    for _ in range(10):
        a.update(_f(320), 0.1)
        b.update(_f(320), 0.1)
    cfg.tracker.use_commanded_rate = True
    pa = a.update(Features.none(), 0.1, cam_rate_rad_s=0.5)  # camera turns left: B moves right
    cfg.tracker.use_commanded_rate = False
    pb = b.update(Features.none(), 0.1, cam_rate_rad_s=0.5)
    assert pa.u_B == pytest.approx(320 + 692.8 * 0.5 * 0.1, abs=1.0) and pb.u_B == pytest.approx(320, abs=0.5)


def test_smooths_noise(cfg):
    import numpy as np
    rng = np.random.default_rng(0)
    cfg.tracker.meas_sigma_px = 1.0  # tuned to the camera noise and a steady target
    cfg.tracker.accel_sigma_px_s2 = 50.0
    tr = FeatureTracker(cfg)
    errs_in, errs_out = [], []
    for _ in range(200):
        z = 320 + rng.normal(0, 1.0)
        out = tr.update(_f(z), 0.1)
        errs_in.append(abs(z - 320))
        errs_out.append(abs(out.u_B - 320))
    assert np.mean(errs_out[20:]) < 0.8 * np.mean(errs_in[20:])


def test_far_away_it_predicts_longer(cfg):
    """At 3-4 m (dl ~ 9 px) detections flicker: B is kept through max_missed_far frames."""
    tr = FeatureTracker(cfg)
    for _ in range(10):
        tr.update(_f(320, dl=9.0), 0.1)
    for _ in range(cfg.tracker.max_missed_far):
        assert tr.update(Features.none(), 0.1).B_f
    assert not tr.update(Features.none(), 0.1).B_f

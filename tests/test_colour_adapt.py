"""Online colour adaptation: bounded widening of the classes, its measurements on rendered
views, teaching by confident detections in the pipeline, and the reset after a long loss."""

import colorsys
import copy
import math

import numpy as np
import pytest

from vdock.config import Config
from vdock.sim.real_light import palette_config
from vdock.sim.renderer import Renderer
from vdock.vision.colour_adapt import CLASSES, ColourAdapter, measure, normalised
from vdock.vision.detector import MarkerDetector
from vdock.vision.pipeline import VisionPipeline


def _adapter(**kw) -> ColourAdapter:
    d = Config().detector
    for k, v in kw.items():
        setattr(d, k, v)
    return ColourAdapter(d)


def test_a_class_widens_towards_its_observed_hue_by_a_bounded_amount():
    a = _adapter(adapt_max_shift_deg=10.0)
    base = {n: (r.lo, r.hi) for n, r in a.ranges().items()}
    assert base["blue"] == (192.0, 280.0) and base["red"] == (320.0, 24.0)
    a.hue["red"] = 322.0  # 2 deg inside the low end: widened to keep 8 deg of margin
    assert a.ranges()["red"].lo == pytest.approx(314.0)
    a.hue["red"] = 300.0  # 20 deg outside: at most 10 deg
    assert a.ranges()["red"].lo == pytest.approx(310.0)
    assert a.ranges()["red"].hi == 24.0  # the other end stays
    a.hue["green"] = 130.0  # well inside: unchanged
    assert (a.ranges()["green"].lo, a.ranges()["green"].hi) == base["green"]


def test_a_class_never_grows_into_another_class():
    a = _adapter(adapt_max_shift_deg=30.0)
    a.hue["blue"] = 186.0  # green ends at 184 deg
    r = a.ranges()
    assert 184.0 < r["blue"].lo < 192.0
    a.hue["yellow"] = 80.0  # green starts at 84 deg
    assert 76.0 < a.ranges()["yellow"].hi < 84.0
    lut = a.lut()
    # every hue keeps at most one class, and the configured classes keep all their hues
    cfg_lut = MarkerDetector(Config())._lut
    assert ((lut[:181] == cfg_lut[:181]) | (cfg_lut[:181] == 0)).all()


def test_the_saturation_floor_only_lowers_and_not_below_its_floor():
    a = _adapter(adapt_sat_floor=0.2, norm_sat_min=0.3)
    assert a.sat_min() == pytest.approx(0.3)
    a.sat["yellow"] = 0.9
    assert a.sat_min() == pytest.approx(0.3)
    a.sat["yellow"] = 0.35
    assert a.sat_min() == pytest.approx(0.245)
    a.sat["yellow"] = 0.05
    assert a.sat_min() == pytest.approx(0.2)


def test_it_measures_the_marker_colours_normalised_to_its_bands(cfg):
    """On an ideal view the measured hues are the design colours' against the design black and
    white (the renderer's colours)."""
    det = MarkerDetector(cfg)
    img = Renderer(cfg, seed=3).render(0, -120, math.pi / 2, 0)
    d = det.detect(img)
    got = measure(img, d)
    assert set(got) == set(CLASSES)
    c = cfg.benchmark.colours
    k, w = np.array(c.black[::-1], float), np.array(c.white[::-1], float)
    for n in CLASSES:
        want_h, want_s = normalised(np.array(getattr(c, n)[::-1], float), k, w)
        dh = (got[n][0] - want_h + 180) % 360 - 180
        assert abs(dh) < 4.0 and got[n][1] == pytest.approx(want_s, abs=0.08), n


def _print_with_blue_at(cfg: Config, hue_deg: float) -> Config:
    """A print whose blue ink, normalised to its black and white bands, has hue ``hue_deg``."""
    c = cfg.benchmark.colours
    k, w = np.array(c.black, float), np.array(c.white, float)
    n = np.array(colorsys.hsv_to_rgb(hue_deg / 360.0, 0.8, 0.85))
    c2 = copy.deepcopy(c)
    c2.blue = (k + n * (w - k)).tolist()
    from vdock.sim.real_light import PrintLook
    return palette_config(cfg, PrintLook({k_: list(getattr(c2, k_)) for k_ in
                                          ("red", "green", "blue", "yellow", "black", "white")}))


def test_taught_classes_find_a_print_the_configured_ones_miss_and_a_long_loss_resets_them():
    """A print whose blue lies near the blue class's end (196 deg; the class starts at 192)
    teaches the pipeline; a print whose blue lies past it (189 deg) is then found with R, which
    the configured classes miss; the marker hidden for longer than adapt_reset_s brings the
    configured classes back."""
    cfg = Config()
    cfg.detector.adapt = True
    teach, test = _print_with_blue_at(cfg, 196.0), _print_with_blue_at(cfg, 189.0)
    pose = (0.0, -110.0, math.pi / 2, 0.0)
    plain = MarkerDetector(cfg)
    far_img = Renderer(test, seed=2).render(*pose)
    assert plain.detect(far_img).features.u_R is None  # the configured classes miss R
    pipe = VisionPipeline(cfg)
    r = Renderer(teach, seed=2)
    for k in range(6):
        pipe.process(r.render(0.0, -110.0, math.pi / 2, 0.3 * k), 1 / 30)
    assert pipe.adapter.adapted and pipe.adapter.ranges()["blue"].lo < 190.0
    d = pipe.detector.detect(far_img)
    assert d.features.u_R is not None
    # hidden: after adapt_reset_s the configured classes are back
    empty = r.render(*pose, marker=False)
    for _ in range(int(math.ceil(cfg.detector.adapt_reset_s / 0.25)) + 1):
        pipe.process(empty, 0.25)
    assert not pipe.adapter.adapted
    assert (pipe.detector._lut == plain._lut).all()
    assert pipe.detector.detect(far_img).features.u_R is None


def test_adaptation_is_off_by_default(cfg):
    assert VisionPipeline(cfg).adapter is None

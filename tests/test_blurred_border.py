"""The blurred colour band's model (vision/blurred_border) and the detector's use of it."""

import math

import cv2
import numpy as np
import pytest

import vdock.vision.detector as detector_mod
from vdock.config import Config
from vdock.sim.nuisance import box_kernel
from vdock.sim.renderer import Renderer
from vdock.sim.virtual_camera import VirtualCamera
from vdock.vision.blurred_border import PANEL_OVER_SEGMENT, _cdf, fit_pair
from vdock.vision.detector import MarkerDetector


def test_the_footprint_is_a_box_as_wide_as_the_blur_convolved_with_the_pixel():
    """_cdf against a numeric integral of box(w) * box(1), for blurs narrower and wider
    than a pixel."""
    for w in (0.0, 0.5, 1.0, 3.0, 12.5):
        x = np.linspace(-10, 10, 40001)
        dx = x[1] - x[0]
        pix = (np.abs(x) <= 0.5).astype(float)
        if w > 0:
            box = (np.abs(x) <= w / 2).astype(float)
            k = np.convolve(pix, box, mode="same") * dx
        else:
            k = pix
        k /= k.sum() * dx
        cdf = np.cumsum(k) * dx
        for off in (-7.0, -3.2, -0.6, 0.0, 0.3, 1.1, 6.4):
            # the share right of a step at -off: the footprint's mass beyond it
            want = 1.0 - np.interp(-off, x, cdf)
            assert _cdf(off, w) == pytest.approx(want, abs=2e-3), (w, off)


def _pair_row(edges, colours, blur_px, n=60, seed=0):
    """A colour band row drawn independently of the model: the pieces area-sampled at 1/8 px,
    blurred by a box, plus noise; columns 0..n-1."""
    fine = np.arange(n * 8) / 8.0 + 1 / 16 - 0.5
    idx = np.searchsorted(np.asarray(edges), fine)
    sig = np.asarray(colours, float)[idx]  # (n*8, 3)
    row = sig.reshape(n, 8, 3).mean(axis=1)
    if blur_px:
        row = cv2.filter2D(row[None].astype(np.float32), -1, box_kernel(blur_px), borderType=cv2.BORDER_REPLICATE)[0]
    return row + np.random.default_rng(seed).normal(0, 0.5, row.shape)


@pytest.mark.parametrize("blur_px", [6.0, 11.0, 15.0])
def test_the_model_finds_b_between_overlapping_ramps(blur_px):
    """L, B and R 4 and 6 px apart under a blur of 6-15 px: B within 0.1 px, the blur within 0.5 px."""
    uL, uB, uR = 26.3, 30.4, 36.6
    oL, oR = uB - PANEL_OVER_SEGMENT * (uB - uL), uB + PANEL_OVER_SEGMENT * (uR - uB)
    colours = [(90, 120, 80), (20, 140, 20), (20, 20, 160), (150, 40, 20), (10, 150, 170), (100, 90, 60)]
    y = _pair_row([oL, uL, uB, uR, oR], colours, blur_px).astype(np.float64)
    u = np.arange(len(y), dtype=np.float64)
    fl, fb, fr, w, rms, step = fit_pair(u, y, uL + 1.5, uB - 1.2, uR + 1.0, PANEL_OVER_SEGMENT)
    assert abs(fb - uB) < 0.1
    assert abs(w - blur_px) < 0.5
    assert rms < 0.04 * step


# clean rendered pair views whose red is 4-6 px wide: under a 12-px blur the area method put B
# 0.9-1.6 px off
_NARROW_PAIRS = [(87.7, -112.5, 2.3717), (77.8, -111.4, 2.1998), (90.3, -121.2, 2.1472)]


@pytest.mark.parametrize("pose", _NARROW_PAIRS)
def test_a_blurred_pair_with_a_narrow_segment_has_b_from_the_model(pose, monkeypatch):
    cfg = Config()
    cfg.camera.response = "linear"  # the clean renderer mixes levels
    t = VirtualCamera(cfg).observe(*pose, 0.0)
    img = cv2.filter2D(Renderer(cfg, seed=3, clutter=0).render_clean(*pose, 0.0), -1, box_kernel(12.0),
                       borderType=cv2.BORDER_REFLECT)
    det = MarkerDetector(cfg).detect(img, explain=True)
    assert det.kind == "pair"
    assert abs(det.features.u_B - t.u_B) < 0.15
    found = [(getattr(det.features, n), getattr(t, n)) for n in ("u_L", "u_R") if getattr(det.features, n) is not None]
    assert found and all(abs(a - b) < 0.3 for a, b in found)  # L and R move with the model where found
    assert any("motion blur of 1" in line for line in det.explain)
    monkeypatch.setattr(detector_mod, "BLUR_MIN_PX", float("inf"))  # the area method alone
    assert abs(MarkerDetector(cfg).detect(img).features.u_B - t.u_B) > 0.8


def test_a_sharp_pair_keeps_the_area_methods_border():
    """Without blur the model is not taken (the area method is the more precise there)."""
    cfg = Config()
    cfg.camera.response = "linear"
    pose = _NARROW_PAIRS[0]
    img = Renderer(cfg, seed=3, clutter=0).render_clean(*pose, 0.0)
    det = MarkerDetector(cfg).detect(img, explain=True)
    assert det.kind == "pair"
    assert not any("motion blur" in line for line in det.explain)


def test_the_model_takes_a_step_sharper_than_a_pixel():
    """A step with no blur drives the fitted blur to 0 (the footprint is the pixel alone): no
    division by zero, and B on the step."""
    from vdock.vision.blurred_border import fit_silhouette

    u = np.arange(40, dtype=np.float64)
    yc = np.where(u[:, None] < 12, 200.0, np.where(u[:, None] < 24, 30.0, 120.0)) * np.ones((1, 3))
    yk = np.where(u[:, None] < 12, 200.0, 10.0) * np.ones((1, 3))
    fb, fr, w, rms, step = fit_silhouette(u, yc, yk, yk.copy(), 12.3, 23.8, PANEL_OVER_SEGMENT)
    assert w < 0.5 and abs(fb - 11.5) < 0.05 and rms < 1e-3 * step


# clean rendered silhouettes under a 12-px blur whose panel's near segment is 8-11 px wide:
# the area method put B 0.9-1.8 px off
_BLURRED_SILHOUETTES = [("S1", (164.8, 69.3, -2.6473)), ("S1", (155.5, 87.0, -2.7309)),
                        ("S2", (-143.5, 81.8, -0.4159)), ("S2", (-198.0, 97.2, -0.3153))]


@pytest.mark.parametrize("kind,pose", _BLURRED_SILHOUETTES)
def test_a_blurred_silhouette_has_b_from_the_model_of_its_bands(kind, pose, monkeypatch):
    cfg = Config()
    cfg.camera.response = "linear"
    t = VirtualCamera(cfg).observe(*pose, 0.0)
    img = cv2.filter2D(Renderer(cfg, seed=3, clutter=0).render_clean(*pose, 0.0), -1, box_kernel(12.0),
                       borderType=cv2.BORDER_REFLECT)
    det = MarkerDetector(cfg).detect(img, explain=True)
    assert det.kind == kind
    assert abs(det.features.u_B - t.u_B) < 0.1
    assert any("B from the model of its bands" in line for line in det.explain)
    monkeypatch.setattr(detector_mod, "blurred_silhouette", lambda *a, **k: None)  # the area method alone
    assert abs(MarkerDetector(cfg).detect(img).features.u_B - t.u_B) > 0.8


def _real_light_view(seed: int, index: int):
    from vdock.sim.accuracy import sample_views
    for i, v in enumerate(sample_views(Config(), index + 1, seed, light=1.0)):
        if i == index:
            return v


@pytest.mark.parametrize("seed,index,kind,area_err_px", [(5, 7, "S2", 0.8), (1, 10, "S2", 2.5)])
def test_a_silhouette_under_real_light_has_b_from_the_model(seed, index, kind, area_err_px, monkeypatch):
    """Seed 5 view 7: a sharp S2 (the model's blur 1.9 px), the area method 0.80 px off; seed 1
    view 10: an S2 blurred by 14 px, the area method 2.5 px off."""
    from vdock.sim.real_light import detector_config

    cfg = detector_config(Config(), 1.0)
    v = _real_light_view(seed, index)
    det = MarkerDetector(cfg).detect(v.image)
    assert det.kind == kind and abs(det.features.u_B - v.truth.u_B) < 0.15
    monkeypatch.setattr(detector_mod, "blurred_silhouette", lambda *a, **k: None)
    assert abs(MarkerDetector(cfg).detect(v.image).features.u_B - v.truth.u_B) > area_err_px - 0.1


# clean rendered S3 views with one panel nearly edge-on (its red or blue 1.6-2.6 px wide), blurred:
# taken as silhouettes, their B was 2.4-3.3 px off at 8c47056 (the silhouette's model tied the
# black band's end to B, and the bands run on over the edge-on panel)
_HIDDEN_PANELS = [("S2", (-109.5, -132.1, 0.9840), 12.0), ("S2", (-142.7, -175.0, 0.7242), 12.0),
                  ("S1", (184.8, -229.7, 2.1925), 8.0), ("S1", (155.0, -183.1, 2.2227), 8.0),
                  # its red 2.0 px: fitted from a fixed 3-px start, B came out 5.0 px off (a wrong minimum)
                  ("S1", (48.3, -51.5, 2.3374), 12.0)]


@pytest.mark.parametrize("kind,pose,blur_px", _HIDDEN_PANELS)
def test_a_silhouette_with_the_other_panel_edge_on_beside_it_is_fitted_with_that_panel(kind, pose, blur_px):
    cfg = Config()
    cfg.camera.response = "linear"
    t = VirtualCamera(cfg).observe(*pose, 0.0)
    assert min(t.u_B - t.u_L, t.u_R - t.u_B) < 3  # one panel nearly edge-on
    img = cv2.filter2D(Renderer(cfg, seed=3, clutter=0).render_clean(*pose, 0.0), -1, box_kernel(blur_px),
                       borderType=cv2.BORDER_REFLECT)
    det = MarkerDetector(cfg).detect(img, explain=True)
    assert det.kind == kind
    assert any("nearly edge-on (its bands run on past B" in line for line in det.explain)
    assert abs(det.features.u_B - t.u_B) < 0.25


def test_a_true_silhouettes_bands_end_at_its_border():
    """A silhouette with nothing beside it is not fitted as one with a hidden panel."""
    cfg = Config()
    cfg.camera.response = "linear"
    for kind, pose in _BLURRED_SILHOUETTES:
        img = cv2.filter2D(Renderer(cfg, seed=3, clutter=0).render_clean(*pose, 0.0), -1, box_kernel(12.0),
                           borderType=cv2.BORDER_REFLECT)
        det = MarkerDetector(cfg).detect(img, explain=True)
        assert not any("nearly edge-on (its bands" in line for line in det.explain), pose


def test_a_fit_on_noise_is_not_taken():
    """Squeezed under a wide blur, a piece's colour leaves the scale of light and made B's step
    700-80,000: the rms test (4 % of it) then passed a fit on noise (a fuzzing helper's finding).
    The step's colours are clamped to 0-255, and such fits fail it."""
    from vdock.srgb import light_of_levels
    from vdock.vision.blurred_border import FIT_RMS_MAX, blurred_pair, blurred_silhouette

    tone = light_of_levels("srgb")

    def noise(seed):
        return np.random.default_rng(seed).integers(0, 256, (60, 80, 3), dtype=np.uint8)

    pairs = [blurred_pair(noise(k), tone, 20.0, 40.0, 37.0, 40.0, 43.0) for k in [7] + list(range(40))]
    sils = [blurred_silhouette(noise(k), tone, 20.0, 40.0, 40.0, 50.0) for k in [33] + list(range(40))]
    assert pairs[0] is not None and sils[0] is not None  # fitted, and
    assert all(o[5] <= 442 for o in pairs if o is not None) and all(o[4] <= 442 for o in sils if o is not None)
    assert not [o for o in pairs if o is not None and o[4] <= FIT_RMS_MAX * o[5]]  # none taken
    assert not [o for o in sils if o is not None and o[3] <= FIT_RMS_MAX * o[4]]


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf"), 1e19, -1e19])
def test_the_models_take_non_finite_or_huge_estimates_as_no_fit(bad):
    from vdock.srgb import light_of_levels
    from vdock.vision.blurred_border import blurred_pair, blurred_silhouette

    tone = light_of_levels("srgb")
    img = np.random.default_rng(1).integers(0, 256, (200, 400, 3), dtype=np.uint8)
    args = [100.0, 140.0, 300.0, 310.0, 320.0]
    for k in range(5):
        a = list(args)
        a[k] = bad
        out = blurred_pair(img, tone, *a)
        assert out is None or all(math.isfinite(out[i]) for i in (1, 3, 4, 5))  # (L, R: NaN where unmeasured)
    for k in range(4):
        a = [100.0, 140.0, 310.0, 320.0]
        a[k] = bad
        out = blurred_silhouette(img, tone, *a)
        assert out is None or all(math.isfinite(out[i]) for i in (0, 2, 3, 4))


def test_b_from_a_model_stays_in_the_frame():
    """A blurred pair cut by the frame's left edge: the model put B at -3.8 px (truth 4.8, the
    area method 3.95; a fuzzing helper's finding).  B must lie in the model's window."""
    from vdock.sim.renderer import Renderer as R

    pose = (39.525657660827534, -171.93799729488322, 1.5517521508447139)
    full = cv2.filter2D(R(Config(), seed=2, clutter=120).render(*pose, 0.0), -1, box_kernel(10))
    img = np.ascontiguousarray(full[:, 142:])
    f = MarkerDetector(Config()).detect(img).features
    assert f.u_B is None or f.u_B >= 0.0


def _silhouette_image(blur_px, colours, seed=0):
    """A synthetic S1 under a horizontal blur, drawn in linear light and written in sRGB levels:
    rows 0-19 the black band (background | black | background), 20-39 the colour band
    (background | blue | yellow | background), 40-59 the white band; B at 30.4, R at 42.5."""
    from vdock.srgb import encode

    uB, uR = 30.4, 42.5
    uo = uB + PANEL_OVER_SEGMENT * (uR - uB)
    bgk, bgc, bgw, black, blue, yellow, white = colours
    rows = [_pair_row([uB, uo], [bgk, black, bgk], blur_px, n=80, seed=seed)] * 20
    rows += [_pair_row([uB, uR, uo], [bgc, blue, yellow, bgc], blur_px, n=80, seed=seed + 1)] * 20
    rows += [_pair_row([uB, uo], [bgw, white, bgw], blur_px, n=80, seed=seed + 2)] * 20
    light = np.stack(rows)
    return np.ascontiguousarray(np.round(255.0 * encode(light / 255.0)).clip(0, 255).astype(np.uint8)), uB, uR


@pytest.mark.parametrize("blur_px", [0.0, 6.0, 14.0])
def test_a_silhouettes_model_gives_the_colours_under_the_blur(blur_px):
    """The model's black, colour and white (linear light) are the drawn ones, within 3 % of
    the scale, whatever the blur: what the detector's band check judges where every column
    next to B mixes in the background."""
    from vdock.srgb import light_of_levels
    from vdock.vision.blurred_border import blurred_silhouette

    colours = [(60, 120, 90), (150, 80, 40), (90, 200, 170), (8, 9, 10), (120, 30, 10), (5, 110, 140),
               (170, 180, 190)]
    img, uB, uR = _silhouette_image(blur_px, colours)
    out = blurred_silhouette(img, light_of_levels("srgb"), 20.0 - 0.5, 40.0 - 0.5, uB + 1.0, uR - 1.0)
    assert out is not None and abs(out[0] - uB) < 0.2
    k, c, w, strip = out[6]
    for got, want in ((k, colours[3]), (c, colours[4]), (w, colours[6])):
        assert np.abs(got - np.array(want)).max() < 0.03 * 255, (got, want)
    assert np.isnan(strip).all()  # no other panel beside B


def test_a_silhouette_blurred_across_its_band_column_passes_on_its_models_colours(monkeypatch):
    """Real-light view (seed 0, view 171 of the accuracy set: S1, dl 12.1 px, a 14-px motion
    blur; crop put back): the blur mixes the background into every column of the blue next to
    B, and the column check fails (B was missed).  The model's colours (black, blue, white)
    have the banding: B is found 0.1 px from its truth (514.51 px), and --explain says why."""
    from test_detector import _crop_in_frame

    img = _crop_in_frame("s1_blurred_across_its_band_column.png", (470, 190))
    det = MarkerDetector(Config()).detect(img, explain=True)
    assert det.features.B_f and abs(det.features.u_B - 514.51) < 0.3
    assert any("its bands pass on its model's colours" in line for line in det.explain)
    monkeypatch.setattr(MarkerDetector, "_model_bands_ok", lambda *a: False)  # the columns alone
    assert not MarkerDetector(Config()).detect(img).features.B_f


def test_model_colours_off_the_scale_of_light_are_not_judged():
    """A piece squeezed under a wide blur takes any colour (real light, seed 0 view 138: black
    0, the blue's green and red 255, B 8 px off): colours off the scale give no band check."""
    det = MarkerDetector(Config())
    tone = det._refiner.tone
    ok = np.array([[5.0, 6.0, 7.0], [60.0, 20.0, 5.0], [150.0, 160.0, 170.0]])
    levels = det._levels_of(ok)
    assert np.allclose(tone[np.round(levels).astype(int)], ok, rtol=0.05, atol=0.5)
    for bad in (-30.0, 400.0, float("nan")):
        b = ok.copy()
        b[1, 1] = bad
        assert det._levels_of(b) is None


def test_the_far_border_of_an_edge_on_strip_beside_a_silhouette_is_its_vertex():
    """Real-light view (seed 0, view 53: S3 with its blue panel nearly edge-on, a strip of 2.2 px
    that the coarse search did not segment; crop put back): found as an S2, whose model finds
    the strip beside B.  Its far border is R, reported 0.1 px from the truth (269.60 px) where
    R was missing; the strip's colour is checked to be blue."""
    from test_detector import _crop_in_frame

    img = _crop_in_frame("s2_beside_an_unsegmented_blue_strip.png", (220, 180))
    det = MarkerDetector(Config()).detect(img, explain=True)
    assert det.kind == "S2" and abs(det.features.u_B - 267.44) < 0.3
    assert det.features.u_R is not None and abs(det.features.u_R - 269.60) < 0.3
    assert any("the far border of the other panel's blue strip" in line for line in det.explain)


def test_a_sub_pixel_sliver_beside_a_silhouette_gives_no_vertex():
    """Ideal colours (seed 4, view 10: S2 whose blue panel is edge-on and has no R in the truth):
    the model finds a 0.6-px blue sliver beside B.  Narrower than HIDDEN_VERTEX_MIN_PX, it gives
    no R (a reported R where there is none counts as a swap)."""
    from test_detector import _crop_in_frame
    from vdock.sim.real_light import detector_config

    img = _crop_in_frame("s2_beside_a_sub_pixel_blue_sliver_ideal.png", (330, 180))
    det = MarkerDetector(detector_config(Config(), 0.0)).detect(img, explain=True)
    assert det.kind == "S2" and abs(det.features.u_B - 375.98) < 0.5
    assert any("its blue 0.6 px" in line for line in det.explain) and det.features.u_R is None


def test_a_silhouettes_other_border_moves_with_its_model_only_where_the_two_agree():
    """Real-light view (seed 4, view 38: S1 beside a red panel seen edge-on, a 7.8-px blur; crop
    put back): the model put R 22 px from the truth (470.24 px), nearer L (435.36): a swap.  The
    model's other border is taken only within max(3 px, half the blur) of the area method's."""
    from test_detector import _crop_in_frame

    img = _crop_in_frame("s1_whose_models_r_strays.png", (400, 170))
    f = MarkerDetector(Config()).detect(img).features
    assert f.B_f and abs(f.u_B - 436.38) < 2.0
    assert f.u_R is None or abs(f.u_R - 470.24) < abs(f.u_R - 435.36)


def test_b_may_lie_a_strips_width_from_the_area_methods_border_where_the_strip_is_the_other_panels():
    """Real-light view (seed 1, view 140: S3 with its blue panel nearly edge-on, a strip of 4.6
    px under a 7.7-px blur; crop put back): the area method read the red and the blurred strip
    as one ramp and put B at 108.8 px, past R.  The model finds the strip beside B, blue: B is
    taken from it although 10.5 px from the area method's, 0.03 px from the truth (98.37 px),
    and the strip gives R (truth 103.03 px)."""
    from test_detector import _crop_in_frame

    img = _crop_in_frame("s2_beside_a_blurred_blue_strip_past_its_area_border.png", (40, 180))
    f = MarkerDetector(Config()).detect(img).features
    assert abs(f.u_B - 98.37) < 0.3 and abs(f.u_R - 103.03) < 0.3


def test_under_a_small_blur_b_may_lie_a_border_windows_width_past_the_strip():
    """Real-light view (seed 5, view 92: S3 with its blue panel nearly edge-on, a 3.9-px strip
    under a 1.5-px blur; crop put back): the area method's window took in the yellow past the
    strip and put B at 354.2 px, past R (351.75).  That is farther than the strip and the blur,
    but within the strip and the border window's half-width: B from the model, 0.1 px from the
    truth (347.94 px), and R from the strip."""
    from test_detector import _crop_in_frame

    f = MarkerDetector(Config()).detect(_crop_in_frame("s2_beside_a_blue_strip_whose_area_border_lies_in_the_yellow.png",
                                                       (300, 180))).features
    assert abs(f.u_B - 347.94) < 0.3 and abs(f.u_R - 351.75) < 0.3


def test_a_strip_the_model_finds_inside_a_silhouettes_own_colour_does_not_move_b(monkeypatch):
    """Real-light view (seed 0, view 159: S1 under a 9.5-px blur; crop put back): the model finds
    a 9.9-px "red" strip beside B, which lies inside the blue itself, and B 16.8 px into the
    panel.  The strip's colour is not the other panel's (red), so B stays the area method's,
    within 0.1 px of the truth (500.63 px)."""
    from test_detector import _crop_in_frame

    seen = []
    real = detector_mod.blurred_silhouette
    monkeypatch.setattr(detector_mod, "blurred_silhouette", lambda *a, **k: seen.append(real(*a, **k)) or seen[-1])
    img = _crop_in_frame("s1_whose_model_finds_a_phantom_strip.png", (450, 180))
    f = MarkerDetector(Config()).detect(img).features
    assert any(o is not None and o[5] > 8.0 and o[0] - 500.63 > 10.0 for o in seen)  # the phantom
    assert abs(f.u_B - 500.63) < 0.1


def test_a_silhouettes_colour_ends_at_its_border_on_the_channels_own_scale():
    """Real-light view (seed 15, view 133: an S2 53 px tall before a pink wall, under a warm
    light and an 8.5-px blur; crop put back).  Its black and white bands span 131 levels in red
    but 85 in blue, and the pink differs from the red panel by 27 levels in blue and green: a
    third of the blue's span, but under a quarter of the red's.  Judged on the widest channel's
    span the colour went on past the border, and B was not found; on each channel's own span
    (the normalisation the colour classes use) it ends there."""
    from test_detector import _crop_in_frame

    f = MarkerDetector(Config()).detect(_crop_in_frame("s2_before_a_pink_wall_under_warm_light.png", (100, 90))).features
    assert f.B_f and abs(f.u_B - 222.31) < 0.4 and abs(f.dl - 52.76) < 1.0


def test_a_silhouettes_bands_are_judged_to_end_past_the_other_panel_the_model_found():
    """Real-light view (seed 14, view 35: an S3 with its blue panel nearly edge-on, an 8.5-px
    blue strip under a 13-px blur, its green not beside the red's segment; crop put back).  The
    model finds the strip beside B and its far border R; the black band, colour and white band
    run on past B over that panel, so the check that they end was made at B and failed.  They
    end past the panel's yellow (0.7 of the strip's width past R): there they are judged, and
    B, R are 0.24 and 0.25 px from the truth (469.23, 477.75 px)."""
    from test_detector import _crop_in_frame

    f = MarkerDetector(Config()).detect(_crop_in_frame("s2_with_an_edge_on_blue_strip_whose_bands_end_past_its_yellow.png",
                                                       (420, 185))).features
    assert f.B_f and abs(f.u_B - 469.23) < 0.4 and abs(f.u_R - 477.75) < 0.5


def test_the_fits_small_solver_is_numpys_and_says_when_it_cannot():
    """The Levenberg-Marquardt step's 3-4 parameter system is solved by plain elimination (BLAS
    and LAPACK cost more than the work at that size): numpy's answers on random well-posed
    systems, and False for a singular or non-finite one."""
    from vdock.vision.blurred_border import _solve_small

    rng = np.random.default_rng(4)
    for n in (3, 4):
        for _ in range(200):
            a = rng.normal(size=(n, n)) + n * np.eye(n) * rng.uniform(0.1, 2)
            b = rng.normal(size=n)
            x = np.zeros(n)
            assert _solve_small(np.hstack([a, b[:, None]]), n, x)
            assert np.allclose(x, np.linalg.solve(a, b), rtol=1e-9, atol=1e-12)
        x = np.zeros(n)
        assert not _solve_small(np.zeros((n, n + 1)), n, x)
        bad = np.hstack([np.eye(n), np.ones((n, 1))])
        bad[0, 0] = np.nan
        assert not _solve_small(bad, n, x)

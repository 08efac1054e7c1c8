import math

import cv2
import numpy as np
import pytest

from vdock.sim.renderer import Renderer
from vdock.sim.virtual_camera import VirtualCamera
from vdock.vision.detector import MarkerDetector


@pytest.fixture(scope="module")
def report():
    """The 300 seeded views of seed 0, scored."""
    from vdock.config import Config
    from vdock.sim.accuracy import evaluate
    return evaluate(Config(), 300, 0).report()


def test_accuracy_on_300_seeded_views(report):
    """Scored against the camera model's ground truth, with the issue's targets; figures
    for this and five more seeds are in the issue notes (seed 0: u_B p95 0.55 px)."""
    r = report
    assert r["views"] == 300 and r["empty"] >= 30 and r["B_visible"] >= 200
    assert r["u_B_err_median_px"] <= 0.2
    assert r["dl_rel_err_median"] <= 0.01
    assert r["swaps"] == 0
    assert r["false_B_rate"] <= 0.01
    assert r["B_rate"] >= 0.98
    assert r["L_rate"] >= 0.95 and r["R_rate"] >= 0.95
    assert r["u_B_err_p95_px"] <= 0.6


def test_L_and_R_come_from_their_colour_pairs(cfg):
    det, vc = MarkerDetector(cfg), VirtualCamera(cfg)
    r = Renderer(cfg, seed=4)
    for x, y in ((0, -60), (25, -150), (-25, -150)):
        h = math.atan2(-y, -x)
        f = det.detect(r.render(x, y, h, 0)).features
        t = vc.observe(x, y, h, 0)
        assert f.u_L == pytest.approx(t.u_L, abs=0.5) and f.u_R == pytest.approx(t.u_R, abs=0.5)
        assert f.u_L < f.u_B < f.u_R


def test_silhouettes_in_S1_and_S2(cfg):
    det, vc = MarkerDetector(cfg), VirtualCamera(cfg)
    r = Renderer(cfg, seed=5)
    for x, y, missing in ((150, -60, "L"), (-150, -60, "R")):
        h = math.atan2(-y, -x)
        d = det.detect(r.render(x, y, h, 0))
        t = vc.observe(x, y, h, 0)
        assert d.kind == ("S1" if missing == "L" else "S2")
        assert getattr(d.features, f"u_{missing}") is None
        assert d.features.u_B == pytest.approx(t.u_B, abs=0.5) and d.features.dl == pytest.approx(t.dl, rel=0.02)


def test_range_25cm_to_4m(cfg):
    det, vc = MarkerDetector(cfg), VirtualCamera(cfg)
    r = Renderer(cfg, seed=6)
    for d in (25, 380, 400):
        f = det.detect(r.render(0, -d, math.pi / 2, 0)).features
        t = vc.observe(0, -d, math.pi / 2, 0)
        assert f.B_f and f.dl == pytest.approx(t.dl, rel=0.03)


def test_search_window_and_undistortion(cfg):
    cfg.camera.distortion = [-0.25, 0.08, 0.001, -0.001, 0.0]
    det, vc = MarkerDetector(cfg), VirtualCamera(cfg)
    x, y = 40, -120
    h = math.atan2(-y, -x) + 0.25  # B off-centre, where distortion matters
    img = Renderer(cfg, seed=7).render(x, y, h, 0)
    full = det.detect(img)
    t = vc.observe(x, y, h, 0)
    assert full.features.u_B == pytest.approx(t.u_B, abs=0.3)  # undistorted to the pinhole model
    x0, y0, x1, y1 = full.bbox
    win = det.detect(img, (x0 - 30, y0 - 30, x1 + 30, y1 + 30))
    assert win.window is not None and win.features.u_B == pytest.approx(full.features.u_B, abs=0.05)
    miss = det.detect(img, (0, 0, 60, 60))  # a window with nothing in it
    assert not miss.features.B_f


def _banded_patches(colours):
    """Grey image with a black band, side-by-side colour patches, a white band: a hand-made
    panel face (BGR colours left to right), the spine at x = 300."""
    import numpy as np
    img = np.full((480, 640, 3), 128, np.uint8)
    x = 300
    cv2.rectangle(img, (x, 160), (x + 40 * len(colours) - 1, 219), (10, 10, 10), -1)
    for i, c in enumerate(colours):
        cv2.rectangle(img, (x + 40 * i, 220), (x + 40 * i + 39, 259), c, -1)
    cv2.rectangle(img, (x, 260), (x + 40 * len(colours) - 1, 319), (235, 235, 235), -1)
    return img


def test_a_lone_blue_blob_under_black_is_not_a_silhouette(cfg):
    """S1 needs the panel's yellow right of its blue (unless out of frame or edge-on)."""
    det = MarkerDetector(cfg)
    blue, yellow = (200, 60, 30), (30, 200, 220)
    assert not det.detect(_banded_patches([blue])).features.B_f
    d = det.detect(_banded_patches([blue, yellow]))
    assert d.kind == "S1" and d.features.u_B == pytest.approx(299.5, abs=0.1)
    assert d.features.u_R == pytest.approx(339.5, abs=0.1)


def test_a_clutter_blob_beside_a_silhouette_does_not_hide_it(cfg):
    """A banded red blob touching an S1 blue, out of step with it (its bands 14 px lower), makes
    a red|blue pair that fails; the blue is then tried as the silhouette it is."""
    det = MarkerDetector(cfg)
    blue, yellow, red = (200, 60, 30), (30, 200, 220), (30, 30, 220)
    img = _banded_patches([blue, yellow])
    cv2.rectangle(img, (280, 174), (299, 233), (10, 10, 10), -1)
    cv2.rectangle(img, (280, 234), (299, 273), red, -1)
    cv2.rectangle(img, (280, 274), (299, 333), (235, 235, 235), -1)
    d = det.detect(img)
    assert d.kind == "S1" and d.features.u_B == pytest.approx(299.5, abs=0.1)


def _edge_on_strip(colour, wall, x=300):
    """A panel seen edge-on: a 2-px strip of black over ``colour`` over white, on ``wall``, in
    the marker's proportions (bands 4 cm, colour 5 cm: 32, 40 and 32 rows)."""
    import numpy as np
    img = np.full((480, 640, 3), wall, np.uint8)
    cv2.rectangle(img, (x, 188), (x + 1, 219), (10, 10, 10), -1)
    cv2.rectangle(img, (x, 220), (x + 1, 259), colour, -1)
    cv2.rectangle(img, (x, 260), (x + 1, 291), (235, 235, 235), -1)
    return img


@pytest.mark.parametrize("kind", ["S1", "S2"])
@pytest.mark.parametrize("wall", ["grey", "own colour"])
def test_a_panel_seen_edge_on_is_a_silhouette(cfg, kind, wall):
    """A one-coarse-column strip with no other colour beside it: B at the spine, on a grey wall
    (the edge is in the colour band) and on a wall of the strip's own colour (only in the black
    and white bands).  The S1 spine is the strip's left edge, the S2 spine its right edge."""
    colour = (200, 60, 30) if kind == "S1" else (30, 30, 220)
    d = MarkerDetector(cfg).detect(_edge_on_strip(colour, (128, 128, 128) if wall == "grey" else colour))
    assert d.kind == kind
    assert d.features.u_B == pytest.approx(299.5 if kind == "S1" else 301.5, abs=0.05)
    assert d.features.dl == pytest.approx(40.0, abs=0.1)


@pytest.mark.parametrize("kind, shift_px", [("S1", 1.0), ("S2", 1.0), ("S1", 0.375), ("S1", 0.5)])
def test_a_panel_seen_edge_on_holds_where_it_falls_within_a_pixel(cfg, kind, shift_px):
    """The strip above moved sideways (levels mixed, as the ideal renderer mixes them).  Moved
    by 1 px it falls on two coarse columns, half covered each: it is still a strip, not a lone
    silhouette (whose bands must end at its border 2-4 px in, beyond a 2-px strip), and its
    border window is not moved onto it (its far edge then came into the window).  Before: not
    found at these shifts."""
    colour = (200, 60, 30) if kind == "S1" else (30, 30, 220)
    img = cv2.warpAffine(_edge_on_strip(colour, (128, 128, 128)), np.float32([[1, 0, shift_px], [0, 1, 0]]),
                         (640, 480), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    d = MarkerDetector(cfg).detect(img)
    assert d.kind == kind
    assert d.features.u_B == pytest.approx((299.5 if kind == "S1" else 301.5) + shift_px, abs=0.1)
    assert d.features.dl == pytest.approx(40.0, abs=0.2)


def test_an_edge_on_strips_bands_are_checked_on_the_strip(cfg):
    """Real light, seed 2 view 118 (crop put back): a red strip 1.5 px wide, its spine early in
    its pixel, against a green wall beside the grey back of the other panel.  The bands were
    checked 2 px in from B, in the grey beside the strip: not found.  The column stays on the
    strip: the S2 within 0.5 px of its truth (393.04)."""
    d = MarkerDetector(cfg).detect(_crop_in_frame("s2_edge_on_strip_whose_band_column_was_beside_it.png", (340, 180)))
    assert d.kind == "S2" and d.features.u_B == pytest.approx(393.04, abs=0.5)
    assert d.features.dl == pytest.approx(12.69, abs=0.3)


@pytest.mark.parametrize("kind", ["S1", "S2"])
@pytest.mark.parametrize("black_rows, white_rows", [(60, 32), (32, 60), (12, 32)])
def test_an_edge_on_strip_needs_the_markers_band_heights(cfg, kind, black_rows, white_rows):
    """A one-column strip between a black and a white band of the wrong heights (a dark blob
    over a light one with a sliver of colour between, as in rendered empty scenes under real
    light, 4 of 6 false B on seeds 0-5) is no panel seen edge-on."""
    import numpy as np
    colour = (200, 60, 30) if kind == "S1" else (30, 30, 220)
    img = np.full((480, 640, 3), (128, 128, 128), np.uint8)
    cv2.rectangle(img, (300, 220 - black_rows), (301, 219), (10, 10, 10), -1)
    cv2.rectangle(img, (300, 220), (301, 259), colour, -1)
    cv2.rectangle(img, (300, 260), (301, 259 + white_rows), (235, 235, 235), -1)
    assert not MarkerDetector(cfg).detect(img).features.B_f


def _crop_in_frame(name: str, offset: tuple[int, int]):
    """A stored crop of a rendered frame put back at ``offset`` in a 640x480 frame."""
    from pathlib import Path
    crop = cv2.imread(str(Path(__file__).parent / "data" / name))
    h, w = crop.shape[:2]
    x, y = offset
    return cv2.copyMakeBorder(crop, y, 480 - h - y, x, 640 - w - x, cv2.BORDER_REPLICATE)


def test_a_wide_yellow_box_without_bands_does_not_make_a_blue_box_a_silhouette(cfg):
    """Rendered clutter (seed-1 run 93 of the rendered evaluation, which it led 50 m away): a
    dark-blue box under a black one, over a mauve wall, with a yellow box right of it.  The
    yellow has no black above it and no white below, so it is not a panel's yellow, and the
    blue is no S1 silhouette.  (A yellow sliver, one coarse column, need not show the bands.)"""
    assert not MarkerDetector(cfg).detect(_crop_in_frame("false_b_s1_beside_unbanded_yellow.png",
                                                         (270, 180))).features.B_f


def test_a_silhouettes_yellow_may_take_its_banding_a_few_columns_out(cfg):
    """Rendered real-light view (seed 0, view 195 of the accuracy set, 65 cm, S1; crop put back):
    a horizontal motion blur mixes the blue and yellow into a grey two coarse columns wide at R,
    so the yellow's banding starts three columns out.  It is still the panel's yellow (looked
    for as far out as half the band, like the colour itself): B is found.  Before, the banding
    was looked for in the first three columns only and B was missed."""
    d = MarkerDetector(cfg).detect(_crop_in_frame("s1_yellow_banded_past_a_blurred_border.png", (200, 120)))
    # truth 236.3 px.  The blur is wider than the edge window: until the window followed it out
    # (R's blurred border widened it, test_a_blurred_border_is_followed_out_of_its_window), the
    # edge came out where the seed put the window, 3.6 px into the blue.  Now 2.1 px into it in
    # linear light (the default sRGB response), 0.07 px with the levels read as light: the navy
    # blue brightens across the panel, so its side of the ramp has no plateau in the window
    assert d.kind == "S1" and d.features.u_B == pytest.approx(236.3, abs=2.5)


def test_the_full_resolution_band_check_looks_past_a_blurred_border(cfg):
    """Rendered real-light view (seed 0, view 23 of the accuracy set, S3 at ~70 cm; crop put
    back): a motion blur mixes the columns next to the spine, and the pair's and the blue
    silhouette's band checks fail there; the red silhouette's is made half the border line
    inside the red (as deep as half the segment), where its bands are clean: B is found at its
    truth (414.57 px).  Before, that check sat 2 px from the border and B was missed."""
    f = MarkerDetector(cfg).detect(_crop_in_frame("bands_checked_inside_a_blurred_segment.png", (323, 106))).features
    assert f.u_B == pytest.approx(414.57, abs=0.5)


def test_a_far_silhouettes_green_may_lie_five_columns_out(cfg):
    """Rendered real-light view (seed 0, view 205 of the accuracy set: S2, dl 13.9 px, a
    horizontal motion blur; crop put back): the blur mixes red and green around L over four
    coarse columns, more than half the (7-row) band, so the green's banding starts five columns
    out.  The other colour is looked for at least five columns out: B is found at its truth
    (276.86 px).  Before, three columns, and B was missed."""
    f = MarkerDetector(cfg).detect(_crop_in_frame("s2_green_banded_past_a_blurred_L.png", (216, 180))).features
    assert f.u_B == pytest.approx(276.86, abs=0.5)


def test_a_silhouettes_green_sliver_beside_the_far_panels_back_needs_no_banding(cfg):
    """Rendered real-light view (seed 0, view 52 of the accuracy set: S2 from behind the right
    panel, dl 25.9 px; crop put back): the right panel's grey back hides all but three coarse
    columns of the left panel's green, and cuts its black band as short, so the green has no
    banding of its own.  A sliver of up to three columns is accepted as the panel's green: B is
    found at its truth (261.03 px).  Before, only two columns were, and B was missed."""
    f = MarkerDetector(cfg).detect(_crop_in_frame("s2_green_sliver_beside_the_far_panels_back.png",
                                                  (200, 162))).features
    assert f.u_B == pytest.approx(261.03, abs=0.5)


def test_a_green_sliver_without_the_far_panels_back_beyond_it_makes_no_silhouette(cfg):
    """Rendered real-light view (seed 5, view 90: S1 at 170 cm, a glossy print's glare on the
    black band; crop put back): the glare over the blue makes a "red" strip in the black band,
    with a sliver of "green" left of it and the green-grey wall beyond.  Without the far panel's
    grey back beyond the sliver it is no panel's hidden green: no S2 with B at the true R
    (221.8 px, 30 px from the true B, with a swapped L).  The sliver rule without that check
    reported it."""
    d = MarkerDetector(cfg).detect(_crop_in_frame("s2_sliver_rule_needs_the_far_panels_back.png", (131, 170)))
    assert not (d.features.B_f and abs(d.features.u_B - 191.63) > 3.0)


def test_an_edge_on_panel_under_sensor_noise_keeps_its_band_heights(cfg):
    """Rendered real-light view (seed 0, view 67: an S2 panel seen edge-on at dl 63 px, read
    noise of ~10 levels in its black band; crop put back): the band heights are measured with
    up to two noisy rows in a row, and B is found at its truth (164.56 px)."""
    f = MarkerDetector(cfg).detect(_crop_in_frame("edge_on_s2_under_sensor_noise.png", (43, 50))).features
    assert f.u_B == pytest.approx(164.56, abs=0.6)


@pytest.mark.parametrize("name, offset", [("false_b_edge_on_s2.png", (284, 182)),
                                          ("false_b_edge_on_s1.png", (370, 60))])
def test_background_under_a_dark_blob_is_not_an_edge_on_silhouette(cfg, name, offset):
    """Rendered empty scenes (crops, put back where they were in the frame) in which a patch of
    background, one coarse column under a dark blob and over a light one, passed for an edge-on
    silhouette: the S2 one shows the "spine" in no band, the S1 one only in the black band.
    Both gave a B before the rule; the S2 kind led a docking run away from the dock."""
    assert not MarkerDetector(cfg).detect(_crop_in_frame(name, offset)).features.B_f


@pytest.mark.parametrize("name, offset, u_b", [
    ("s1_whose_blue_and_yellow_blend_to_a_red_strip_past_r.png", (60, 170), 97.00),
    ("s1_read_inside_its_blue_where_it_runs_on_past_an_edge_on_strip.png", (80, 170), 111.80)])
def test_an_edge_on_strip_is_judged_in_the_full_resolution_columns(cfg, name, offset, u_b):
    """Rendered real-light S1 views (crops put back), each taken for a panel seen edge-on, a
    strip one coarse column wide with no other colour beside it in the coarse classes.  Seed 12
    view 150 (dl 14.9 px): the blue and yellow blend to a red strip just past R, with the blue
    banded left of it in the full-resolution columns; it gave an S2 with B 12.4 px off.  Seed
    28 view 252 (dl 17.7 px): a highlight over the blue's black band leaves the coarse banding
    only at its right end, next to R, and the blue runs on banded left of that strip; it gave
    an S1 with B 17.2 px off.  Neither is an edge-on strip: no B there."""
    d = MarkerDetector(cfg).detect(_crop_in_frame(name, offset))
    assert not (d.features.B_f and abs(d.features.u_B - u_b) > 3.0)


def test_an_edge_on_strip_must_end_at_b_in_two_bands_or_in_its_colour_alone(cfg):
    """Rendered real-light S1 view (seed 18 view 30, dl 15.6 px; crop put back): the yellow's
    outer end blends with the wall into a red strip, taken for an S2 panel seen edge-on, with
    B 15.3 px off.  Across that "B" only the white band changes: beyond a panel lies
    background, one surface that looks like one band at most, or the other panel, which
    changes the colour alone.  No B there.  (A strip against a wall of its own colour,
    changing in its black and white bands, still is one:
    test_a_panel_seen_edge_on_is_a_silhouette.)"""
    d = MarkerDetector(cfg).detect(_crop_in_frame("s1_whose_yellow_end_blends_to_a_red_strip.png", (120, 170)))
    assert not (d.features.B_f and abs(d.features.u_B - 163.06) > 3.0)


def test_a_bright_blue_blob_beside_the_spine_is_not_taken_into_the_segment(cfg):
    """Rendered close S1 view (40 cm, run 146 of the rendered evaluation): a light-blue clutter
    box touches the spine.  Its columns have a mid-grey wall above and below, which passed the
    coarse banding test when "black" meant below 0.75 of the run's value, so the box joined
    the marker's blue and the spine was looked for at the box's far edge.  Black now means below
    ``detector.black_ratio`` (0.5) of it, as the config says."""
    img = _crop_in_frame("s1_beside_blue_clutter.png", (250, 0))
    t = VirtualCamera(cfg).observe(38.7, -10.5, math.radians(164.8), 0.0)
    d = MarkerDetector(cfg).detect(img)
    assert d.kind == "S1"
    assert d.features.u_B == pytest.approx(t.u_B, abs=0.2) and d.features.dl == pytest.approx(t.dl, rel=0.01)


def test_border_step_direction_names_the_edge(monkeypatch):
    """S1 against a blue wall: the spine shows only in the black and white bands, while the
    blue|yellow edge of the panel is the only step in its colour band.  That step falls in
    B - R where the spine's rises (BORDER_SIGN), so a window put on it (a seed off by the blue's
    width) finds no spine there instead of taking the far edge for B."""
    import numpy as np

    import vdock.vision.junctions as junctions
    from vdock.vision.junctions import JunctionJob, JunctionRefiner, Segment
    blue, yellow = (200, 60, 30), (30, 200, 220)
    img = np.full((480, 640, 3), blue, np.uint8)
    cv2.rectangle(img, (300, 160), (311, 219), (10, 10, 10), -1)
    cv2.rectangle(img, (306, 220), (311, 259), yellow, -1)
    cv2.rectangle(img, (300, 260), (311, 319), (235, 235, 235), -1)

    def spine(x):
        seg = Segment("blue", x, 220, 6, 40, 219.5, 219.5, 259.5, 259.5, 1.0)
        return JunctionRefiner(4).refine(img, [JunctionJob(None, seg, ("bg", "blue"))])[0]

    assert spine(300).u == pytest.approx(299.5, abs=0.01)
    assert spine(306) is None
    # (the compiled planner's table of BORDER_SIGN, one row per pair)
    monkeypatch.setattr(junctions, "_BORDER_SIGN", np.zeros_like(junctions._BORDER_SIGN))
    assert spine(306).u == pytest.approx(305.5, abs=0.01)  # the far edge


def test_border_slope_prior_follows_the_lens(cfg):
    """With distortion the prior slope is the lens model's slope of a vertical line."""
    import numpy as np
    from vdock.sim.lens import project_camera_points
    cfg.camera.distortion = [-0.3, 0.1, 0.001, -0.001, 0.0]
    det, cam = MarkerDetector(cfg), cfg.camera
    K = cam.matrix()
    for X in (-40.0, 5.0, 30.0):
        pts = np.array([[X, -20.0, 100.0], [X, -20.01, 100.0]])
        uv = project_camera_points(pts, K[0, 0], K[1, 1], K[0, 2], K[1, 2], cam.distortion)
        slope = (uv[1, 0] - uv[0, 0]) / (uv[1, 1] - uv[0, 1])
        assert det._vertical_slope(uv[:1, 0], uv[:1, 1])[0] == pytest.approx(slope, abs=2e-3)
    assert abs(slope) > 0.02  # it matters: a vertical prior would be off by more than its sd


def test_rejects_garbage_input(cfg):
    import numpy as np
    det = MarkerDetector(cfg)
    with pytest.raises(ValueError):
        det.detect(np.zeros((10, 10), np.uint8))
    assert not det.detect(np.zeros((480, 640, 3), np.uint8)).features.B_f
    assert not det.detect(cv2.resize(np.full((4, 4, 3), 255, np.uint8), (640, 480))).features.B_f


def _turning_views(cfg, n=36, rate_deg_s=15.0, dt=1 / 30):
    """The camera panning at ``rate_deg_s`` while the robot creeps toward the dock."""
    from vdock.sim.nuisance import Nuisance
    r, vc = Renderer(cfg, seed=3, clutter=150), VirtualCamera(cfg)
    x, y = 30.0, -150.0
    h = math.atan2(-y, -x)
    for k in range(n):
        servo = -20 + rate_deg_s * dt * k
        yield (r.render(x, y + 0.8 * k, h, servo, Nuisance(noise_sigma=2, seed=k)),
               vc.observe(x, y + 0.8 * k, h, servo))


def test_pipeline_tracks_from_the_last_frames_segments(cfg):
    """Between searches the detector refines from the last frame's segments moved by the
    predicted image motion of the pan; it is as accurate as a search."""
    from vdock.vision.pipeline import VisionPipeline
    pipe = VisionPipeline(cfg)
    errs = []
    for img, t in _turning_views(cfg):
        det = pipe.detect(img, 1 / 30, math.radians(15.0))
        assert det.features.B_f
        errs.append(abs(det.features.u_B - t.u_B))
    assert pipe.tracked == 30 and pipe.windowed == 5 and pipe.full == 1  # a search every 6th frame
    assert max(errs) < 0.3


def test_tracking_refuses_a_wrong_prediction(cfg):
    """Seeds moved the wrong way land on one colour: no edge there, so no detection from them
    (the pipeline then searches); the right prediction tracks."""
    det = MarkerDetector(cfg)
    (a, _), (b, tb) = list(_turning_views(cfg, n=2, rate_deg_s=240.0))  # 8 px of image motion
    prev = det.detect(a)
    good = det.track(b, prev, shift_px=tb.u_B - prev.features.u_B)
    assert good is not None and good.tracked and good.features.u_B == pytest.approx(tb.u_B, abs=0.2)
    assert det.track(b, prev, shift_px=0.0) is None
    assert det.track(b, prev, shift_px=-(tb.u_B - prev.features.u_B)) is None


def test_refinement_uses_the_lens_slope(cfg):
    """B near the image edge under strong distortion: with the lens model's slope as the border's
    prior, u_B is within 0.06 px; with a vertical prior it is off by more than 0.1 px."""
    cfg.camera.distortion = [-0.3, 0.1, 0.001, -0.001, 0.0]
    x, y = 40, -120
    h = math.atan2(-y, -x) + 0.35
    img, t = Renderer(cfg, seed=7).render(x, y, h, 0), VirtualCamera(cfg).observe(x, y, h, 0)
    lens, vertical = MarkerDetector(cfg), MarkerDetector(cfg)
    vertical._refiner.vertical_slope = None
    assert abs(lens.detect(img).features.u_B - t.u_B) < 0.06
    assert abs(vertical.detect(img).features.u_B - t.u_B) > 0.1


def test_a_silhouette_whose_other_ink_is_as_dark_as_its_black_band_is_found_by_its_bands(cfg):
    """Rendered real-light view (seed 0, view 235 of the accuracy set: S2, dl 24.3 px; crop put
    back): this print's black ink is as bright as its faded green in every channel, so the green
    has no colour class and the red silhouette has no other colour beside it.  Its black band
    above B and white band below both end at the border, and have the marker's heights: B is
    found at its truth (198.47 px).  Before, any silhouette without its other colour was
    rejected."""
    d = MarkerDetector(cfg).detect(_crop_in_frame("s2_green_as_dark_as_its_black_band.png", (90, 140)))
    assert d.kind == "S2" and d.features.u_B == pytest.approx(198.47, abs=0.5)


def test_a_lone_colour_box_whose_bands_go_on_past_its_edge_is_no_silhouette(cfg):
    """Rendered real-light empty scene (seed 5, view 52; crop put back): a blue box on a grey
    floor, a pink blob under it.  The floor above it passes for a black band and the blob for a
    white one, with the marker's heights (the blob leaves the frame), but the floor goes on past
    the box's left edge: no B.  With the heights alone this was a false S1 at 297.9 px."""
    d = MarkerDetector(cfg).detect(_crop_in_frame("false_b_lone_blue_box_on_a_floor.png", (230, 200)), explain=True)
    assert not d.features.B_f
    assert any("colour and white band do not all end at its border" in w for w in d.explain)  # --explain says so


def test_spurs_are_cut_from_a_segments_box():
    """One coarse column of "blue" reaching up from a segment into its black band (a dark line
    crossing it) made the box too tall to be a segment; the box is the body's rows again.  A
    one-column strip (a panel seen edge-on) keeps every row."""
    from vdock.vision.kernels import segment_boxes

    def box(m: np.ndarray) -> list:
        return segment_boxes(m, np.array([[0, 0, m.shape[1], m.shape[0]]], np.int64), 5)[:, :4].tolist()

    m = np.zeros((22, 15), np.uint8)
    m[11:, :14] = 1
    m[:11, 14] = 1
    assert box(m) == [[0, 11, 15, 11]]
    assert box(np.ones((12, 1), np.uint8)) == [[0, 0, 1, 12]]
    slant = np.tril(np.ones((10, 10), np.uint8))  # a steep slanted edge loses its one-pixel tip only
    assert box(slant) == [[0, 1, 10, 9]]


def test_a_segments_box_gives_the_bands_rows_one_column_in_from_its_ends():
    """The band's first and last rows are read one column in from each end of a segment's box
    (the end column is often a partly covered one); a box under half set is no segment."""
    from vdock.vision.kernels import segment_boxes

    m = np.zeros((12, 16), np.uint8)
    m[2:10, 1:14] = 1
    m[4:8, 0] = m[4:8, 15] = 1  # the end columns, partly covered: not read
    m[3:9, 14] = 1  # one column in from the right end the band is shorter
    out = segment_boxes(m, np.array([[0, 0, 16, 12]], np.int64), 5).tolist()
    assert out == [[0, 2, 16, 8, 0, 7, 1, 6]]  # (its empty rows are cut first)
    sparse = np.zeros((10, 10), np.uint8)
    sparse[:, ::3] = 1
    assert len(segment_boxes(sparse, np.array([[0, 0, 10, 10]], np.int64), 5)) == 0


def test_a_floor_of_the_colour_between_a_dark_and_a_light_disc_is_no_silhouette(cfg):
    """Rendered real-light frame of a docking run (seed 1, run 161 of `vdock eval --camera rendered
    --light 1`; crop put back): a navy floor between a black disc above and a beige one below
    passes for a blue band between the black and the white, with the marker's heights, and both
    discs end at the candidate's border (79 and 89 levels across it).  The floor goes on past
    it (2 levels across): no B.  With the black and white checked alone this was an S1 at
    333.4 px, dl 73 px, that the robot chased for 225 s, 12 m away from the dock.  (Since the
    floor's two banded pieces are grown into one, the border refinement already rejects it;
    the lone blue box on a floor pins the check that the bands end at the border.)"""
    assert not MarkerDetector(cfg).detect(_crop_in_frame("false_b_floor_between_a_dark_and_a_light_disc.png",
                                                         (280, 180))).features.B_f


def test_a_pairs_green_counts_by_its_own_bands_when_glare_hides_it_from_the_reds(cfg):
    """Rendered real-light view (seed 0, view 257 of the accuracy set: a pair, dl 28.4 px; crop put
    back): glare lights the middle of the black band, so judged against the red's references the
    green left of it is no green and L was not looked for.  The green has the banding of its
    own: L is found at its truth (73.96 px)."""
    f = MarkerDetector(cfg).detect(_crop_in_frame("pair_green_hidden_from_the_reds_glared_black_band.png",
                                                  (20, 130))).features
    assert f.u_B == pytest.approx(109.01, abs=0.5) and f.u_L == pytest.approx(73.96, abs=0.5)


@pytest.mark.parametrize("name, offset, u_l, u_b", [
    # seed 4 view 119: dl 32.4 px, a faded green under a warm light
    ("pair_green_without_a_coarse_pixel.png", (140, 150), 220.88, 234.18),
    # seed 3 view 239: dl 20.8 px
    ("pair_far_green_without_a_coarse_pixel.png", (220, 180), 268.02, 274.73),
])
def test_l_is_refined_at_the_reds_outer_end_where_no_coarse_pixel_is_green(cfg, name, offset, u_l, u_b):
    """Rendered real-light views of a pair (crops put back) whose green has no pixel of its
    colour class at half resolution, so L was not looked for.  A panel's red always ends at its
    green: L is refined at the red's outer end, and found at its truth."""
    d = MarkerDetector(cfg).detect(_crop_in_frame(name, offset), explain=True)
    assert "green 0," in d.explain[0]  # the coarse classes took no green
    assert d.kind == "pair" and d.features.u_B == pytest.approx(u_b, abs=0.6)
    assert d.features.u_L == pytest.approx(u_l, abs=0.3)


@pytest.mark.parametrize("name, offset, kind, u_b", [
    # seed 0 view 82: a highlight on the red's top left cuts the colour's runs short of the
    # black band in ten columns; the piece left of them (green beside it) went first, B 56 px left
    ("s2_red_cut_by_a_highlight.png", (117, 30), "S2", 287.0),
    # seed 2 view 21: a wide highlight over the blue leaves a 2-px strip at its yellow; the
    # strip passed for an edge-on S1, B 87 px right
    ("s1_blue_cut_by_a_highlight.png", (316, 45), "S1", 475.08),
    # seed 5 view 247: a highlight at L leaves a 2-px strip of red beside the green, which went
    # first (green beside it), B 62 px left, on L
    ("s2_red_strip_split_off_by_a_highlight.png", (94, 118), "S2", 193.95),
])
def test_a_panel_cut_in_pieces_by_a_highlight_is_one_segment(cfg, name, offset, kind, u_b):
    """Real-light views (a glossy print's highlight) whose panel the banded search found in
    pieces, and the piece whose edge beside the highlight is no border gave B.  Each piece grows
    through the columns of its own ink with the white band below, and the overlapping pieces are
    one segment: B at its truth."""
    d = MarkerDetector(cfg).detect(_crop_in_frame(name, offset), explain=True)
    assert d.kind == kind and d.features.u_B == pytest.approx(u_b, abs=0.5)
    assert any(" grown to x=" in w for w in d.explain)  # --explain says so


def test_a_silhouette_at_the_frames_edge_shows_its_border_in_its_colour_and_in_a_band(cfg):
    """A silhouette whose other colour would lie out of the frame is taken only when its border
    shows in its colour band and goes on through its black or white band, as a panel's edge does.  Rendered real-light
    frames: seed 5 view 49, an S2 red whose green is left of the frame (found, B at its truth,
    121.80 px), and the empty scene of seed 1 view 130, a light-blue line across a dark wall at
    the frame's right edge (an S1 at 629.3 px before, with the edge in neither band).  The border
    must show in the colour band too."""
    d = MarkerDetector(cfg).detect(_crop_in_frame("s2_at_the_frames_edge.png", (0, 52)))
    assert d.kind == "S2" and d.features.u_B == pytest.approx(121.80, abs=0.5)
    d = MarkerDetector(cfg).detect(_crop_in_frame("false_b_line_at_the_frames_edge.png", (520, 220)), explain=True)
    assert not d.features.B_f
    assert any("would lie out of the frame" in w for w in d.explain)  # --explain says so
    # seed 0 view 71 with the sensor's effects alone (empty): a purple wall between a green line
    # and a light disc at the left edge, the "border" the disc's curved edge, in no colour row.
    # (Since band edges leave their plateaus' noise out, 1c6354c's child, its band edges fail the
    # full-resolution bands first; the rule still stands behind it)
    d = MarkerDetector(cfg).detect(_crop_in_frame("false_b_disc_under_a_purple_wall_at_the_frames_edge.png",
                                                  (0, 230)), explain=True)
    assert not d.features.B_f
    assert any("would lie out of the frame" in w or "full-resolution bands" in w for w in d.explain)


def test_a_silhouettes_other_colour_counts_only_with_its_border_found(cfg):
    """Rendered real-light empty scene (seed 2 view 65; crop put back): a navy triangle under a
    black disc, over a lavender floor, grows until it touches a yellow box.  The yellow beside it
    made it an S1, but the two have no border the refinement finds (R), as a panel's two colours
    have in 957 of 960 true silhouettes; judged without it, the triangle's bands go on past its
    edge: no B.  (An S1 at 497.6 px before.)"""
    d = MarkerDetector(cfg).detect(_crop_in_frame("false_b_navy_triangle_beside_a_yellow_box.png", (440, 290)),
                                   explain=True)
    assert not d.features.B_f
    assert any("its yellow has no subpixel border with it (R)" in w for w in d.explain)  # --explain says so


def test_a_pair_shows_its_green_or_its_yellow_unless_out_of_the_frame(cfg):
    """Rendered real-light frame (seed 5 view 232; crop put back): a one-column red strip at the
    edge of a large blue box, 388 px from the marker, made a pair that scored first and was
    accepted with neither L nor R.  A pair shows its green or its yellow with their border (all
    864 true pair detections of 3600 views did) unless that side is out of the frame: rejected,
    and the marker's S2 is found, B at its truth (467.29 px)."""
    d = MarkerDetector(cfg).detect(_crop_in_frame("pair_of_a_red_strip_and_a_blue_box_beside_a_far_s2.png", (40, 160)),
                                   explain=True)
    assert d.kind == "S2" and d.features.u_B == pytest.approx(467.29, abs=1.0)
    assert any("pair with neither its green (L) nor its yellow (R) found" in w for w in d.explain)


def _banded_border(edge_u: float, blur_px: float, left_bgr: tuple, right_bgr: tuple, in_light: bool = False):
    """A border at ``edge_u`` between two colours (black band rows 20-39, colour 40-79, white
    80-99), area-sampled at 1/8 px and blurred horizontally by a ``blur_px`` box: mixed and
    blurred in the levels, or, ``in_light``, in linear light and written in sRGB levels, as a
    camera does."""
    from vdock import srgb
    from vdock.sim.nuisance import box_kernel
    to, back = (srgb.decode, srgb.encode) if in_light else ((lambda x: x), (lambda x: x))
    H, W, ss = 120, 200, 8
    img = np.full((H, W, 3), to(128 / 255.0), np.float32)
    left = (np.arange(W * ss) + 0.5) / ss - 0.5 < edge_u  # subsamples left of the edge
    for y0, y1, a, b in ((20, 40, (30, 30, 30), (30, 30, 30)), (40, 80, left_bgr, right_bgr),
                         (80, 100, (235, 235, 235), (235, 235, 235))):
        row = np.where(left[:, None], to(np.array(a) / 255.0), to(np.array(b) / 255.0))
        img[y0:y1] = row.reshape(W, ss, 3).mean(axis=1)
    if blur_px:
        img = cv2.filter2D(img, -1, box_kernel(blur_px), borderType=cv2.BORDER_REPLICATE)
    return np.clip(np.rint(255.0 * back(img)), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("blur_px", [0.0, 8.0, 14.0])
@pytest.mark.parametrize("seed_off_px", [-3, 0, 3])
def test_a_blurred_border_is_followed_out_of_its_window(blur_px, seed_off_px):
    """A horizontal motion blur wider than the border's edge window (11 px) fills it with the
    ramp: its end samples are no plateaus, and the area method returns the window's centre,
    i.e. wherever the coarse seed put it.  The window is widened while the ramp still slopes at
    an end, up to 12 px each side: the border comes out at its place from a seed 3 px off.
    (Before: -3.4 and +1.7 px off at a 14-px blur.)"""
    from vdock.vision.junctions import JunctionJob, JunctionRefiner, Segment
    img = _banded_border(100.25, blur_px, (40, 40, 200), (200, 60, 40))
    red = Segment("red", 60, 40, 40 + seed_off_px, 40, 39.5, 39.5, 79.5, 79.5, 1.0)
    blue = Segment("blue", 100 + seed_off_px, 40, 40 - seed_off_px, 40, 39.5, 39.5, 79.5, 79.5, 1.0)
    f = JunctionRefiner(5).refine(img, [JunctionJob(red, blue, ("red", "blue"))])[0]
    assert f is not None and f.u == pytest.approx(100.25, abs=0.1) and f.v == pytest.approx(39.5, abs=0.1)


def test_band_edges_under_sensor_noise_leave_their_plateaus_noise_out():
    """dl is the distance between two band edges, each the line through a dozen columns'
    area-method edges.  Under noise of 10 levels (a dim webcam), the samples beyond 1 px of a
    band edge are its plateaus exactly (no motion blur crosses it) and 12 columns a side average
    the rest: over 40 noisy frames of a sharp pair, dl rms 0.034 px and unbiased (6 columns and
    every sample: 0.081 px)."""
    from vdock.vision.junctions import JunctionJob, JunctionRefiner, Segment
    rng = np.random.default_rng(1)
    clean = _banded_border(100.25, 0.0, (40, 40, 200), (200, 60, 40))
    red = Segment("red", 60, 40, 40, 40, 39.5, 39.5, 79.5, 79.5, 1.0)
    blue = Segment("blue", 100, 40, 40, 40, 39.5, 39.5, 79.5, 79.5, 1.0)
    refiner = JunctionRefiner(5)
    dl_err = []
    for _ in range(40):
        img = np.clip(clean + rng.normal(0, 10, clean.shape), 0, 255).astype(np.uint8)
        f = refiner.refine(img, [JunctionJob(red, blue, ("red", "blue"))])[0]
        dl_err.append(f.v_bottom - f.v - 40.0)
    assert np.sqrt(np.mean(np.square(dl_err))) < 0.05 and abs(np.mean(dl_err)) < 0.02


def test_a_border_is_located_in_linear_light():
    """A motion blur mixes light, and a camera writes the mix through its tone curve: a 6-px
    blurred step from a dark background to a bright blue, left in sRGB levels, is no longer
    symmetric, and the area method put the silhouette's border 0.86 px towards the dark side.
    With ``camera.response`` "srgb" (the default) the border rows are decoded to light first:
    within 0.05 px.  ("linear", for a raw sensor, reads the levels as light.)"""
    from vdock.vision.junctions import JunctionJob, JunctionRefiner, Segment
    img = _banded_border(100.25, 6.0, (40, 40, 40), (230, 90, 30), in_light=True)  # dark grey | bright blue
    blue = Segment("blue", 100, 40, 40, 40, 39.5, 39.5, 79.5, 79.5, 1.0)
    job = JunctionJob(None, blue, ("bg", "blue"))
    srgb_u = JunctionRefiner(5, response="srgb").refine(img, [job])[0].u
    levels_u = JunctionRefiner(5, response="linear").refine(img, [job])[0].u
    assert srgb_u == pytest.approx(100.25, abs=0.05)
    assert levels_u < 100.25 - 0.5


def test_a_silhouettes_border_against_a_wall_of_its_colour_is_the_spine_in_its_bands():
    """An S2's red (R - B 120 levels) beside an orange wall (R - B 120 too), noise of 10 levels:
    the colour rows' scalar has no step at the border, and noise gave two of them an edge
    elsewhere, which outvoted the black and white rows' edges (they were dropped for
    disagreeing): B 1.2 px off in one of 20 noisy frames and not found in 3.  The spine's edge
    shows in the black and the white band alike; where those agree and the colour rows found
    an edge in under half their rows, the band rows are the border: all 20 within 0.55 px of it
    (the edge at 99.5 px), from the band rows."""
    from vdock.vision.junctions import JunctionJob, JunctionRefiner, Segment
    red = Segment("red", 60, 40, 40, 40, 39.5, 39.5, 79.5, 79.5, 1.0)
    for seed in range(20):
        rng = np.random.default_rng(seed)
        img = np.empty((120, 200, 3))
        img[:] = (70, 110, 190)  # the orange wall, BGR
        img[20:40, :100], img[40:80, :100], img[80:100, :100] = (30, 30, 30), (60, 60, 180), (225, 225, 225)
        img = np.clip(img + rng.normal(0, 10.0, img.shape), 0, 255).astype(np.uint8)
        f = JunctionRefiner(5).refine(img, [JunctionJob(red, None, ("red", "bg"))])[0]
        assert f is not None and abs(f.u - 99.5) < 0.55 and f.black_rows >= 2 and f.white_rows >= 2, seed


@pytest.mark.parametrize("name, offset, kind, u_b", [
    # a rendered docking under real light (seed 0, run 1, 24.2 s, near the dock): a blue panel in
    # pieces under a shadow's edge; the piece right of a line 42 px inside it was an S1, with the
    # panel's yellow beside it, and the tracker carried the wrong B into Parking (1.45 cm off)
    ("s1_read_at_a_line_inside_its_blue_panel.png", (250, 0), None, None),
    # real-light view (seed 9, view 208): the red panel's left end, cut off by a highlight, was an
    # edge-on S2 strip 43 px from B; the panel's right end is the S2 (B 482.16 px)
    ("s2_read_at_a_line_inside_its_red_panel.png", (400, 140), "S2", 482.16),
])
def test_a_silhouettes_b_is_no_line_inside_a_panel(cfg, name, offset, kind, u_b):
    """A silhouette whose black band, colour and white band all go on across its B is a line
    inside a panel, not the marker's edge, and is not taken (crops put back)."""
    d = MarkerDetector(cfg).detect(_crop_in_frame(name, offset))
    assert (d.kind or None) == kind
    if u_b is not None:
        assert abs(d.features.u_B - u_b) < 0.3


def test_an_s2_whose_white_band_lies_in_a_shadow_is_found(cfg):
    """Rendered real-light view (seed 1, view 49: an S2, dl 44.4 px, a shadow's edge across its
    lower half; crop put back): the white band in the shade was darker in red than the lit red
    above it, so neither the coarse runs nor the full-resolution bands had the banding.  Judged
    in the light of each band (kernels._across_a_shade) B is 0.28 px from the truth (460.78)."""
    f = MarkerDetector(cfg).detect(_crop_in_frame("s2_whose_white_band_lies_in_a_shadow.png", (380, 110))).features
    assert f.B_f and abs(f.u_B - 460.78) < 0.5 and abs(f.u_L - 417.99) < 1.0 and abs(f.dl - 44.38) < 1.0


def test_a_navy_disc_under_a_dark_green_one_is_no_s1(cfg):
    """Rendered real-light empty scene (seed 17, view 62; crop put back): a navy disc under a
    dark-green one, over a blue-grey wall.  The navy's thirds differ by its noise, under 15
    levels: no shade is taken across it, and no B is found."""
    assert not MarkerDetector(cfg).detect(_crop_in_frame("false_b_navy_disc_under_a_dark_green_one.png",
                                                         (470, 30))).features.B_f


def test_an_s2_before_a_wall_of_nearly_its_colour_is_found(cfg):
    """Rendered real-light view (seed 15, view 181: an S2, dl 20.7 px, before an orange wall
    that the colour classes call red; crop put back): the border was not found (two colour rows
    with an edge, elsewhere).  From the black and white bands' rows B is 0.09 px from the truth
    (430.67 px), dl 0.15 px."""
    d = MarkerDetector(cfg).detect(_crop_in_frame("s2_before_an_orange_wall.png", (370, 170)))
    assert d.kind == "S2" and abs(d.features.u_B - 430.67) < 0.3 and abs(d.features.dl - 20.67) < 0.5
    assert abs(d.features.u_L - 406.63) < 0.3


@pytest.mark.parametrize("name, offset, u_b, u_r", [
    # seed 0 view 98 (dl 11.3 px): an 8-px blue strip with no segment at half resolution; was an
    # S2 without R
    ("pair_with_an_edge_on_blue_strip_unsegmented.png", (290, 180), 343.42, 354.02),
    # seed 3 view 53 (dl 11.2 px): a 3-px strip; the S2's B was its blue|yellow edge, 4.4 px off
    ("s2_read_at_r_beside_an_edge_on_blue_strip.png", (60, 180), 122.24, 125.01),
])
def test_an_s2_beside_an_edge_on_blue_strip_and_its_yellow_is_a_pair(cfg, name, offset, u_b, u_r):
    """Rendered real-light views of a pair whose blue panel is nearly edge-on (crops put back):
    the red alone was segmented.  The columns beside B, judged against the red's bands at full
    resolution, show the blue strip and the yellow: the view is refined as a pair, B and R at
    their truth, and --explain says so."""
    d = MarkerDetector(cfg).detect(_crop_in_frame(name, offset), explain=True)
    assert d.kind == "pair" and d.features.u_B == pytest.approx(u_b, abs=0.3)
    assert d.features.u_R == pytest.approx(u_r, abs=0.3)
    assert any("nearly edge-on?): tried as a pair" in w for w in d.explain) and d.explain[-1].startswith("pair")


def test_the_edge_on_blue_strip_holds_wherever_the_marker_falls_within_a_pixel(cfg):
    """The two edge-on strip views above, moved right by 0 to 2 px in eighths (the chroma of a
    JPEG spans 2 px, so which columns read mixed depends on it): B within 0.5 px of its truth
    at every shift, never the blue|yellow edge 2.8 px away, and R found at every shift of the
    3-px strip.  (Before: its B 4.6 px off at 3 of the 17 shifts.)"""
    det = MarkerDetector(cfg)
    for name, offset, u_b, want_r in (("pair_with_an_edge_on_blue_strip_unsegmented.png", (290, 180), 343.42, False),
                                      ("s2_read_at_r_beside_an_edge_on_blue_strip.png", (60, 180), 122.24, True)):
        img = _crop_in_frame(name, offset)
        for k in range(17):
            moved = cv2.warpAffine(img, np.float32([[1, 0, k / 8], [0, 1, 0]]), (640, 480), flags=cv2.INTER_LINEAR,
                                   borderMode=cv2.BORDER_REPLICATE)
            f = det.detect(moved).features
            assert f.u_B == pytest.approx(u_b + k / 8, abs=0.5), (name, k)
            assert f.u_R is not None or not want_r, (name, k)


@pytest.mark.parametrize("name, offset, kind, u_b", [
    ("pair_far_sharp_border_through_a_jpegs_chroma.png", (140, 180), "pair", 194.315),  # seed 0 view 296
    ("s1_far_sharp_border_through_a_jpegs_chroma.png", (60, 190), "S1", 117.904),  # seed 0 view 30
])
def test_a_sharp_border_is_located_in_levels_where_a_jpeg_mixed_its_chroma(cfg, name, offset, kind, u_b):
    """Rendered real-light views (no motion blur, JPEG; far, dl 10.6-10.7 px; crops put back).
    A JPEG codes the chroma of 2x2 pixels as one sample and mixes it back as levels, and a
    red|blue border's R - B is nearly all chroma: read in light, as a blur would have mixed it,
    B came out 0.69 and 0.63 px off.  A ramp as narrow as these (spread under
    kernels.SHARP_RAMP_PX) is read in levels: within 0.3 px.  (test_a_border_is_located_in_linear_light
    pins the blurred side.)"""
    f = MarkerDetector(cfg).detect(_crop_in_frame(name, offset))
    assert f.kind == kind and f.features.u_B == pytest.approx(u_b, abs=0.3)


def test_the_simulated_camera_sets_the_response_the_detector_reads(cfg):
    """The real-light camera model blurs light and encodes it in sRGB; the ideal renderer mixes
    and blurs levels.  A detector reading the simulator's frames takes the simulated camera's
    response, whatever the configured one (sim/real_light.detector_config)."""
    from vdock.sim.real_light import detector_config
    assert cfg.camera.response == "srgb"
    assert detector_config(cfg, 1.0) is cfg and detector_config(cfg, 0.5).camera.response == "srgb"
    ideal = detector_config(cfg, 0.0)
    assert ideal.camera.response == "linear" and cfg.camera.response == "srgb"  # a copy
    assert MarkerDetector(ideal)._refiner.tone[200] == 200.0
    assert MarkerDetector(cfg)._refiner.tone[200] == pytest.approx(255.0 * ((200 / 255 + 0.055) / 1.055) ** 2.4)


def test_between_silhouettes_of_equal_standing_the_larger_segment_goes_first(cfg, monkeypatch):
    """Rendered real-light frame (seed 0 run 42 of `vdock eval --camera rendered --light 1`, 40 cm
    from the dock, facing it; crop put back): glare leaves the blue panel its banding in a
    10-px strip at R only, so there is no pair, and both the strip (an S1 with yellow beside it)
    and the whole red (an S2 with green beside it) score alike.  The strip went first and put B
    67 px right, on the strip's edge, three gates running, and the run failed.  Now the larger
    segment goes first: B at its truth (309.5 px).  (Since a panel's pieces grow through the
    highlight, the strip is the whole blue and the view a pair, L and R found too; the rule
    is checked on the pieces as the banded search gives them.)"""
    img = _crop_in_frame("s1_strip_of_a_glared_blue_beside_a_whole_red.png", (190, 80))
    d = MarkerDetector(cfg).detect(img)
    assert d.kind == "pair" and d.features.u_B == pytest.approx(309.5, abs=1.0)
    assert d.features.u_L is not None and d.features.u_R is not None
    from vdock.vision import detector as detector_module

    grow = detector_module.grow_piece

    def not_grown(small, lab, kref, wref, x, y, bw, bh, *args):  # the banded search's pieces, with their references
        out = grow(small, lab, kref, wref, x, y, bw, bh, *args)
        if out[0] >= 0:
            out[:6] = (x, x + bw, -1, -1, -1, -1)
        return out

    monkeypatch.setattr(detector_module, "grow_piece", not_grown)
    d = MarkerDetector(cfg).detect(img)
    # the S2 (which the blue strip beside it then makes a pair) before the strip's S1
    assert d.kind in ("S2", "pair") and d.features.u_B == pytest.approx(309.5, abs=1.0)


def test_an_edge_on_strip_with_the_other_panels_colours_on_its_wrong_side_is_a_blend(cfg):
    """Real-light view (seed 8, view 195: S1 of navy and brown over a mint wall, B at 278.36 px;
    crop put back): the S1's border is not refined, and blue and yellow blur to a red strip at
    R, with blue left of it and yellow right, which passed for an S2 edge-on: B 83 px off.  With
    one panel edge-on the other faces the camera, so the marker's colours cannot lie so: no B
    rather than a wrong one.  A true S1's blue strip beside such a red blend (seed 12, view 33,
    B at 526.60 px) is still found."""
    det = MarkerDetector(cfg).detect(_crop_in_frame("s1_whose_blue_and_yellow_blend_to_a_red_strip_at_r.png",
                                                    (240, 110)), explain=True)
    assert not det.features.B_f or abs(det.features.u_B - 278.36) < 1.0
    assert any("on the wrong side of it" in line for line in det.explain)
    f = MarkerDetector(cfg).detect(_crop_in_frame("s1_far_with_a_red_blend_at_r.png", (480, 180))).features
    assert f.B_f and abs(f.u_B - 526.60) < 0.3


def test_what_is_no_bgr_image_or_window_is_refused_up_front(cfg):
    """detect() and track() take H x W x 3 uint8 frames: anything else is a ValueError saying what
    it got, before any kernel is compiled for its type (a float frame compiled them for 2.7 s and
    then failed inside numba; track() took int16 frames and found B in them).  A window must be
    four finite numbers; a non-finite predicted shift tracks nothing."""
    img = Renderer(cfg).render(0.0, -100.0, 1.5708, 0.0)
    det = MarkerDetector(cfg)
    prev = det.detect(img)
    assert prev.features.B_f
    for bad in (img.astype(np.float32), img[..., 0], img[..., :2], img.astype(np.int16), None, img.tolist()):
        for call in (lambda x: det.detect(x), lambda x: det.track(x, prev, 0.0)):
            with pytest.raises(ValueError, match="expected a BGR image"):
                call(bad)
    for window in ((0, 0, float("nan"), 480), (0, 0, float("inf"), 480), (0, 0, 10 ** 400, 480), (1, 2, 3), "abcd"):
        with pytest.raises(ValueError, match="window must be four finite numbers"):
            det.detect(img, window=window)
    assert det.detect(img, window=(-50, -50, 10 ** 30, 10 ** 30)).features.B_f  # huge but finite: clipped
    assert det.track(img, prev, float("nan")) is None and det.track(img, prev, 0.0) is not None


def test_tracking_onto_a_frame_narrower_than_the_panel_compiles_nothing(cfg):
    """A frame narrower than a panel clamps the model's segment widths to the frame's width: they
    stay floats, so the compiled band models are not compiled anew for an int (10.9 s in one
    track() call, found by fuzzing)."""
    from vdock.vision import blurred_border

    img = Renderer(cfg).render(0.0, -100.0, 1.5708, 0.0)
    det = MarkerDetector(cfg)
    prev = det.detect(img)
    before = {k: list(getattr(blurred_border, k).signatures) for k in ("_pair_in", "_silhouette_in")}
    for x0 in range(250, 380, 10):
        for shift in (-300.0, -9.1, 0.0, 9.1):
            det.track(img[:, x0:x0 + 30], prev, shift)
            det.detect(img[:, x0:x0 + 30])
    assert {k: list(getattr(blurred_border, k).signatures) for k in before} == before


def test_a_pairs_dl_from_the_side_whose_bottom_edge_fits_when_glare_washes_the_other(cfg):
    """Rendered real-light view (seed 4, view 53 of the accuracy set: a pair 60 cm away, dl 58.4 px;
    crop put back): a glossy print's highlight washes the lower part of the blue into the white
    band, so the blue's bottom edge lies 22 px above the red's and fits worse (rms 0.69 against
    0.09 px over 11-12 columns).  The sides disagreed and the pair was dropped; the blue alone
    then gave an S1 with dl 36 px.  The red's clear fit is the band's bottom: a pair with dl and
    L at their truths (58.43, 366.32 px)."""
    d = MarkerDetector(cfg).detect(_crop_in_frame("pair_whose_blue_is_washed_white_by_glare_below.png", (330, 120)))
    assert d.kind == "pair" and d.features.u_B == pytest.approx(396.88, abs=0.3)
    assert d.features.dl == pytest.approx(58.43, rel=0.01) and d.features.u_L == pytest.approx(366.32, abs=0.5)


def test_band_edges_that_disagree_by_the_clear_fit():
    """junction_kernels._agree: two wide sides' edges 22 px apart are no edge, unless asked for the clear
    fit; then the side with the lower rms over 4 columns or more, at most half the other's."""
    from vdock.vision.junction_kernels import _agree
    v, w = np.array([216.6, 194.2]), np.array([30.0, 72.0])
    assert np.isnan(_agree(v, w, np.array([0.09, 0.69]), np.array([12.0, 11.0]), 2, 9.0, 6.0, False))
    assert _agree(v, w, np.array([0.09, 0.69]), np.array([12.0, 11.0]), 2, 9.0, 6.0, True) == 216.6
    assert _agree(v, w, np.array([0.69, 0.09]), np.array([12.0, 11.0]), 2, 9.0, 6.0, True) == 194.2
    assert np.isnan(_agree(v, w, np.array([0.3, 0.4]), np.array([12.0, 11.0]), 2, 9.0, 6.0, True))  # not clear
    assert _agree(v, w, np.array([0.5, 0.0]), np.array([12.0, 2.0]), 2, 9.0, 6.0, True) == 216.6  # 2 columns: no vote
    assert np.isnan(_agree(v, w, np.array([0.0, 0.0]), np.array([3.0, 2.0]), 2, 9.0, 6.0, True))
    assert _agree(np.array([216.6, 214.0]), w, np.zeros(2), np.zeros(2), 2, 9.0, 6.0, False) == pytest.approx(215.3)


def test_a_pair_whose_red_box_reaches_three_columns_over_the_blue(cfg):
    """Rendered real-light view (seed 2, view 218 of the accuracy set: a pair, dl 32.4 px; crop put
    back): two red pixels in the black band over the blue, joined to the red by the row closing,
    carry the red's box 3 coarse columns (6 px) past the spine.  It was not paired with the blue,
    and the blue alone gave an S1 without L; as a pair, L is found at its truth (417.41 px)."""
    d = MarkerDetector(cfg).detect(_crop_in_frame("pair_whose_red_box_reaches_over_the_blue.png", (380, 160)))
    assert d.kind == "pair" and d.features.u_B == pytest.approx(456.54, abs=0.3)
    assert d.features.u_L == pytest.approx(417.41, abs=0.5)


def test_a_pairs_l_is_refined_a_column_out_when_the_reds_box_begins_inside_it(cfg):
    """Rendered real-light view (seed 4, view 212 of the accuracy set: a pair 158 cm away, dl
    22.8 px; crop put back): the coarse column at L mixes green and red into an orange of
    neither class, and noise in the red's dark channels splits the next column's run, so the
    red's box begins 3 px right of L and L's border window held one green pixel: no L.  Refined
    again with the red's end a coarse column out, L is at its truth (512.60 px)."""
    d = MarkerDetector(cfg).detect(_crop_in_frame("pair_whose_red_box_begins_a_column_inside_l.png", (470, 180)))
    assert d.kind == "pair" and d.features.u_B == pytest.approx(524.36, abs=0.3)
    assert d.features.u_L == pytest.approx(512.60, abs=0.3)


def test_an_s2_whose_white_band_a_shadow_darkens_below_the_red(cfg):
    """Rendered real-light view (seed 2, view 286 of the accuracy set: an S2 near the dock, dl
    69.3 px; crop put back): a soft shadow's edge crosses the white band, so over the band's
    height its median has 0.79 of the red's red channel, where the rows next to the red have
    0.95 of it, and the full-resolution band check refused B.  Its light falls by one factor in
    all channels from the near third to the far: a shade, and the white is its near third.  B
    at its truth (336.84 px)."""
    d = MarkerDetector(cfg).detect(_crop_in_frame("s2_whose_white_band_is_shaded_below.png", (200, 80)))
    assert d.kind == "S2" and d.features.u_B == pytest.approx(336.84, abs=0.3)
    assert d.features.dl == pytest.approx(69.33, rel=0.01)

"""The compiled banding test of the coarse stage, on hand-made columns; the warm-up."""

import numpy as np

from vdock.vision.kernels import banded_runs


BLACK, WHITE = (20, 20, 20), (240, 240, 240)
COLOUR = {1: (30, 30, 220), 2: (20, 200, 240), 3: (60, 170, 30), 4: (200, 60, 30)}  # BGR of classes 1-4


def _lut():
    from vdock.config import Config
    from vdock.vision.detector import _hue_lut
    return _hue_lut(Config().detector)


def _column(run: tuple[int, int], cid: int, above=BLACK, below=WHITE, H: int = 14):
    """One BGR column: ``above`` over the run (rows run[0]..run[1]-1) of class ``cid``'s colour,
    ``below`` under it."""
    col = np.empty((H, 1, 3), np.uint8)
    col[:run[0]] = above
    col[run[0]:run[1]] = COLOUR[cid]
    col[run[1]:] = below
    return col


def _lab(img):
    lab, kref, wref = banded_runs(img, _lut(), 8.0, 1.35, 0.9, 0.55, 0.85, 0.3, 0.25, 0.5)
    return lab


def test_a_banded_run_keeps_its_class():
    for cid in (1, 2, 3, 4):
        lab = _lab(_column((3, 9), cid))
        assert lab[:, 0].tolist() == [0, 0, 0] + [cid] * 6 + [0] * 5


def test_the_class_is_judged_against_the_bands_whatever_the_light():
    """The same column under a dim warm light (the camera balancing it only partly): every
    channel scaled, blue most; the raw blue is barely saturated, the normalised one is blue."""
    gain = np.array([0.45, 0.55, 0.65])  # BGR
    for cid in (1, 2, 3, 4):
        img = np.clip(_column((3, 9), cid).astype(float) * gain, 0, 255).astype(np.uint8)
        assert _lab(img)[3:9, 0].tolist() == [cid] * 6


def test_runs_without_the_banding_are_dropped():
    assert not _lab(_column((3, 9), 1, above=COLOUR[1])).any()  # a wall of the colour above: no black band
    assert not _lab(_column((3, 9), 1, above=(150, 150, 150))).any()  # grey above: not darker than the colour
    assert not _lab(_column((3, 9), 1, below=COLOUR[4])).any()  # colour below: no white band
    assert not _lab(_column((3, 9), 4, below=(120, 230, 120))).any()  # a mint wall below is no lit paper
    assert not _lab(_column((0, 9), 1)).any()  # the run starts at the frame's edge
    assert not _lab(_column((3, 4), 1)).any()  # one row: too short


def test_columns_are_independent_and_runs_of_two_colours_split():
    img = np.hstack([_column((3, 9), 1), _column((3, 9), 4, above=COLOUR[4])])
    lab = _lab(img)
    assert (lab[:, 0] == 1).sum() == 6 and not lab[:, 1].any()
    # red directly above blue in one column: the blue run has no black band above it
    img = _column((3, 9), 1)
    img[6:9] = COLOUR[4]
    assert not _lab(img).any()


def test_a_faint_tinted_black_splits_from_a_dark_ink_by_its_chroma():
    """A print's black ink a tinted grey nearly as bright as a dark, faded blue's brightest
    channel (measured on a rendered print under a lamp): their levels differ by less than the
    run's jump, their chroma by a factor of five, so the run splits there and the blue is judged
    against that black."""
    black, blue, paper = (70, 75, 78), (100, 50, 45), (137, 148, 162)
    col = _column((7, 13), 4, above=black, below=paper, H=18)
    col[7:13] = blue
    col[:3] = (150, 150, 150)  # the wall above the marker
    lab = _lab(col)
    assert lab[:, 0].tolist() == [0] * 7 + [4] * 6 + [0] * 5


def test_a_run_is_classified_by_its_interior_without_its_end_rows():
    """A run of 3 rows or more is judged on its interior, past its anti-aliased end rows: red
    between two yellow end rows of the same brightest and darkest levels (one run) is red; the
    mean over the whole run would be yellow."""
    col = _column((3, 6), 1, H=12)
    col[3] = col[5] = (30, 220, 220)
    assert _lab(col)[3:6, 0].tolist() == [1, 1, 1]
    col[4] = (30, 220, 220)  # the interior yellow too
    assert _lab(col)[3:6, 0].tolist() == [2, 2, 2]


def _default_lab(img):
    """The class image of ``img`` under the detector's default colour model."""
    from vdock.config import Config
    from vdock.vision.detector import MarkerDetector
    return banded_runs(img, _lut(), *MarkerDetector(Config())._model)[0]


def _shaded_column(shade_in_band: bool, level: float = 0.76):
    """Black over a red run (rows 10-29) over white, 40 rows.  A shade (all channels times
    ``level``) covers the white band and, with ``shade_in_band``, the run's last 7 rows as well;
    without it the whole run is lit and the white below is dimmer than the red in red by more
    than the colour model allows: a grey, not paper."""
    col = np.empty((40, 1, 3), np.float64)
    col[:10], col[10:30], col[30:] = BLACK, COLOUR[1], WHITE
    col[30:] *= level
    if shade_in_band:
        col[23:30] *= level
    return np.rint(col).astype(np.uint8)


def test_a_run_under_a_shades_edge_is_judged_in_the_light_of_each_band():
    """A shadow's edge across the lower part of a red panel leaves its white band darker in red
    than the run's mean allows (0.92 of it): judged on the mean, no banding.  The light falls
    by one factor in all channels from the run's top third to its bottom third; the white taken
    back to the top's light by that factor is paper, and the run keeps its class.  Where the run
    is lit throughout, nothing says the white is shaded: a grey below a red stays unbanded."""
    assert (_default_lab(_shaded_column(True))[10:30, 0] == 1).all()
    assert not _default_lab(_shaded_column(False)).any()


def test_a_dim_inks_noise_is_no_shade():
    """A navy run whose halves differ by 10 % of its dim brightness (12 levels over the
    channels, under 15) is not judged as under a shade: noise on a dark ink does that (real
    light: a navy disc under a dark-green one passed for an S1 on an empty scene when it was).
    Its "black" is too bright for the blue-grey "white" below, and would not be with the white
    taken up by a tenth."""
    col = np.empty((40, 1, 3), np.float64)
    navy = np.array((90.0, 15.0, 15.0))
    col[:10], col[10:20], col[20:30], col[30:] = (50, 66, 28), navy, 0.9 * navy, (97, 76, 56)
    assert not _default_lab(np.rint(col).astype(np.uint8)).any()


def test_the_warm_up_loads_the_kernels_for_the_types_the_detector_passes():
    """A detection after the detector's warm-up compiles nothing more: no first-frame stall."""
    from vdock.config import Config
    from vdock.sim.renderer import Renderer
    from vdock.vision import kernels
    from vdock.vision.detector import MarkerDetector

    cfg = Config()
    det = MarkerDetector(cfg)
    from vdock.vision import junction_kernels
    names = [(kernels, k) for k in ("_run_codes", "_judge_runs", "refine_profiles", "class_beside", "colour_beside", "grow_piece",
                                    "band_steps", "column_band_class", "columns_class", "segment_boxes",
                                    "levels_of", "closed_class_mask", "_extremes")]
    names += [(junction_kernels, k) for k in ("plan_profiles", "assemble_fits", "refine_jobs")]
    from vdock.vision import blurred_border
    # (its fits, residual and band profiles are compiled into these two, called only from them)
    names += [(blurred_border, k) for k in ("_silhouette_in", "_pair_in")]
    before = {k: list(getattr(m, k).signatures) for m, k in names}
    assert all(before.values())
    det.detect(Renderer(cfg).render(0.0, -100.0, 1.5708, 0.0))
    det.detect(Renderer(cfg).render(0.0, -100.0, 1.5708, 0.0), window=(200, 100, 440, 300))
    assert det.detect(Renderer(cfg).render(30.0, -150.0, 1.77, 0.0)).features.B_f
    assert det.detect(Renderer(cfg).render(150.0, -60.0, 2.76, 0.0)).kind == "S1"
    # a pair under a 12-px motion blur: its band's model (vision/blurred_border) is fitted
    import cv2
    from vdock.sim.nuisance import box_kernel
    blurred = cv2.filter2D(Renderer(cfg, seed=3, clutter=0).render_clean(87.7, -112.5, 2.3717, 0.0), -1,
                           box_kernel(12.0))
    assert any("motion blur" in line for line in det.detect(blurred, explain=True).explain)
    assert {k: list(getattr(m, k).signatures) for m, k in names} == before


def _refs(kref, wref, lab, y, x, h, w, cid):
    """A segment's black and white references as the coarse stage takes them (grow_piece)."""
    from vdock.vision.kernels import grow_piece

    out = grow_piece(kref, lab, kref, wref, x, y, w, h, cid, _lut(), 0.3)
    return out[6:] if out[0] >= 0 else np.zeros(0)


def test_a_segments_references_are_numpys_medians_over_the_class_pixels():
    """A segment's black and white references: the per-channel medians over its class's pixels
    in its box, as np.median gives them (odd and even counts), and nothing for an absent class."""
    rng = np.random.default_rng(3)
    kref = rng.integers(0, 256, (12, 15, 3), dtype=np.uint8)
    wref = rng.integers(0, 256, (12, 15, 3), dtype=np.uint8)
    lab = rng.integers(0, 3, (12, 15), dtype=np.uint8)
    for (y, x, h, w) in ((2, 3, 7, 9), (0, 0, 12, 15), (5, 5, 2, 3)):
        sel = lab[y:y + h, x:x + w] == 1
        got = _refs(kref, wref, lab, y, x, h, w, 1)
        want = np.r_[np.median(kref[y:y + h, x:x + w][sel], axis=0), np.median(wref[y:y + h, x:x + w][sel], axis=0)]
        assert np.array_equal(got, want)
    assert len(_refs(kref, wref, lab, 0, 0, 12, 15, 4)) == 0


def test_a_large_segments_references_come_from_a_grid_of_its_pixels():
    """Over a few hundred class pixels the medians come from a grid of about 200 of them: within
    a level or two of np.median over all, on a smooth light's noise."""
    rng = np.random.default_rng(4)
    kref = np.clip(rng.normal(40, 5, (60, 60, 3)), 0, 255).astype(np.uint8)
    wref = np.clip(rng.normal(200, 5, (60, 60, 3)), 0, 255).astype(np.uint8)
    lab = (rng.random((60, 60)) < 0.7).astype(np.uint8)
    got = _refs(kref, wref, lab, 0, 0, 60, 60, 1)
    sel = lab == 1
    want = np.r_[np.median(kref[sel], axis=0), np.median(wref[sel], axis=0)]
    assert np.abs(got - want).max() <= 2.0


def _panel_with_a_highlight_and_a_wall():
    """Coarse columns of one blue panel (black band rows 0-5, blue 6-13, white 14-18) whose
    columns 4-7 have a highlight over the black band's lower four rows, and a wall of the same blue
    (top to bottom) from column 12 on."""
    col = lambda above: np.vstack([_column((6, 14), 4, above=above, below=WHITE, H=19), [[(90, 90, 90)]]])  # noqa: E731
    img = np.hstack([col(BLACK)] * 4 + [col(BLACK)] * 4 + [col(BLACK)] * 4 + [np.full((20, 1, 3), COLOUR[4], np.uint8)] * 4)
    img[2:6, 4:8] = (200, 200, 200)  # the highlight: the colour's runs there start under a light grey
    return np.ascontiguousarray(img, dtype=np.uint8)


def test_a_panel_cut_by_a_highlight_grows_back_whole_but_not_into_a_wall_of_its_colour():
    """The banded search gives the panel as two pieces (columns 0-3 and 8-11); each grows
    through the highlight's columns (its ink, the white band below) to the other, and stops at
    the wall, under which there is no white band."""
    from vdock.vision.kernels import banded_runs, grow_piece

    img = _panel_with_a_highlight_and_a_wall()
    lab, kref, wref = banded_runs(img, _lut(), 8.0, 1.35, 0.9, 0.55, 0.85, 0.3, 0.25, 0.5)
    cols = np.flatnonzero((lab == 4).any(axis=0)).tolist()
    assert cols == [0, 1, 2, 3, 8, 9, 10, 11]  # the pieces as the banded search gives them
    for x in (0, 8):
        out = grow_piece(img, lab, kref, wref, x, 6, 4, 8, 4, _lut(), 0.3)
        assert out[:2].tolist() == [0, 12]
        grown_end = 4 if x == 0 else 2  # the rows of the blue at the grown end
        assert out[grown_end:grown_end + 2].tolist() == [6, 13]


# a warm paper and black under a warm light, as a camera gives them (BGR): the blue is the dimmest
_WARM_K, _WARM_W, _WARM_RED = np.array([41.0, 61, 80]), np.array([126.0, 167, 211]), np.array([49.0, 72, 204])


def _warm_red_column(mid):
    """A coarse column of a red panel under the warm light: black band rows 0-5, ``mid`` (BGR)
    in the colour rows 6-13, white band rows 14-18."""
    col = np.empty((19, 1, 3))
    col[:6], col[6:14], col[14:] = _WARM_K, mid, _WARM_W
    return np.rint(col).astype(np.uint8)


def test_a_highlight_is_the_line_towards_the_sensors_white():
    """A glossy print's highlight adds the same light to every channel of the camera.  Against
    a warm paper (its blue span 85 levels, its red 131) that is no grey in the normalised
    colours but a blue-white, and the red ink under it turns magenta: its column still continues
    the panel.  A blend of the red with a blue (its red channel down) is no highlight."""
    from vdock.vision.kernels import _panel_column
    pc = (_WARM_RED - _WARM_K) / (_WARM_W - _WARM_K)
    lit = np.array([88.0, 94, 205])  # as one seen (real light): normalised blue +0.46, green +0.21, red +0.01
    blend = 0.6 * _WARM_RED + 0.4 * np.array([150.0, 70, 40])
    lut = _lut()
    for mid, continues in ((_WARM_RED, True), (lit, True), (blend, False)):
        img = _warm_red_column(mid)
        assert _panel_column(img, 0, 8, 12, 14, 17, 1, _WARM_K, _WARM_W, pc, lut, 0.25) == continues, mid
    spread = (lit - _WARM_K) / (_WARM_W - _WARM_K) - pc
    assert spread.max() - spread.min() > 0.25  # the grey test alone did not take it


def test_a_panel_grows_past_no_column_of_the_other_panels_ink():
    """A red piece grows over one odd column (a highlight clipped white) to a column of its ink,
    but not over a column of the blue beside it (its border with the other panel: a blur of the
    blue and the yellow beyond may look like red with a highlight)."""
    from vdock.vision.kernels import grow_segment
    pc = (_WARM_RED - _WARM_K) / (_WARM_W - _WARM_K)
    red, blue = _warm_red_column(_WARM_RED), _warm_red_column((90.0, 60, 50))
    clipped = _warm_red_column((255.0, 255, 255))  # a highlight clipped white: bluish, normalised
    lut = _lut()
    for gap, end in ((clipped, 5), (blue, 2)):
        img = np.ascontiguousarray(np.hstack([red] * 3 + [gap] + [red] * 2))
        assert grow_segment(img, 0, 2, 8, 12, 14, 17, 1, _WARM_K, _WARM_W, pc, lut, 0.25, 20, 1) == end


def test_a_class_mask_is_closed_along_rows_as_opencvs_closing_with_a_1x3_kernel():
    """The coarse stage's class masks, closed in one compiled pass: the same pixels as
    cv2.morphologyEx(MORPH_CLOSE, 1 x 3) gives on random class images (gaps of 1-2 pixels
    filled, the row's end pixel beside a set one too), and the class's count before it."""
    import cv2

    from vdock.vision.kernels import closed_class_mask

    rng = np.random.default_rng(5)
    for t in range(400):
        h, w = (int(x) for x in rng.integers(1, 25, 2))
        lab = rng.integers(0, 5, (h, w)).astype(np.uint8)
        if t % 2:
            lab = np.where(rng.random((h, w)) < rng.random(), 4, 0).astype(np.uint8)
        for cid in (1, 4):
            want = cv2.morphologyEx((lab == cid).astype(np.uint8), cv2.MORPH_CLOSE, np.ones((1, 3), np.uint8))
            got, n = closed_class_mask(lab, cid)
            assert np.array_equal(got, want) and n == int((lab == cid).sum())


def test_a_small_images_extremes_are_opencvs():
    """Below ``SMALL_PX`` (a tracked window) each pixel's brightest and darkest channel come from
    one compiled call, not OpenCV's seven: the same planes as cv2 gives them."""
    import cv2

    from vdock.vision.kernels import SMALL_PX, _extremes

    rng = np.random.default_rng(2)
    for h, w in ((1, 1), (3, 7), (58, 62), (64, SMALL_PX // 64)):
        img = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        b, g, r = cv2.split(img)
        mx, mn = _extremes(img)
        assert np.array_equal(mx, cv2.max(b, cv2.max(g, r)))
        assert np.array_equal(mn, cv2.min(b, cv2.min(g, r)))


def test_a_colour_band_whose_bottom_third_is_black_is_no_shade():
    """A column's colour rows lit in their top third and black (0, 0, 0) in their bottom third
    have no shade factor to take the white back by: no class, not a division by zero (found by
    fuzzing the detector with noise images: a ZeroDivisionError out of detect())."""
    from vdock.config import Config
    from vdock.vision.detector import MarkerDetector
    from vdock.vision.kernels import column_band_class

    det = MarkerDetector(Config())
    img = np.zeros((40, 1, 3), np.uint8)
    img[10:14] = (60, 160, 40)
    assert column_band_class(img, 0, 0, 8, 10, 22, 24, 32, det._lut, *det._model[2:]) == 0


def _runs_by_column_walk(mx: np.ndarray, mn: np.ndarray, chroma_min: float, jump: float) -> np.ndarray:
    """The run codes of kernels._run_codes, by the plain column walk it replaced (float64): down
    each column, a run goes on while a pixel is chromatic and within ``jump`` of the run's mean."""
    H, W = mx.shape
    slack = 2.0 * chroma_min
    codes = np.zeros((H, W), np.uint8)
    for c in range(W):
        n = 0
        for r in range(H):
            a, b = float(mx[r, c]), float(mn[r, c])
            if a - b < chroma_min:
                n = 0
                continue
            if n:
                sa, sb = smx / n, smn / n
                if not (a > jump * sa + 0.25 * slack or sa > jump * a + 0.25 * slack or b > jump * sb + slack
                        or sb > jump * b + slack or a - b > jump * (sa - sb) + slack
                        or sa - sb > jump * (a - b) + slack):
                    codes[r, c] = 1
                    smx, smn, n = smx + a, smn + b, n + 1
                    continue
            codes[r, c] = 2
            smx, smn, n = a, b, 1
    return codes


def test_runs_split_where_the_column_walk_splits_them():
    """The row-wise, branch-free run test (float32, eight columns an instruction) splits the
    columns of a real-light frame where a plain float64 walk down each column does: a channel
    extreme or the chroma leaving the run's mean by the jump factor, or a grey pixel."""
    import cv2

    from vdock.config import Config
    from vdock.sim.real_light import SiteCamera
    from vdock.sim.renderer import Renderer
    from vdock.vision.kernels import _run_codes

    cfg = Config()
    site = SiteCamera.of(cfg, 3, 1.0)
    img = Renderer(site.cfg, seed=3, clutter=180).render(20.0, -120.0, 1.75, 0.0, light=site.light)
    small = cv2.resize(img, (157, 118), interpolation=cv2.INTER_AREA)  # (not a multiple of 8 wide)
    mx, mn = small.max(axis=2), small.min(axis=2)
    want = _runs_by_column_walk(mx, mn, 8.0, 1.35)
    got = _run_codes(mx, mn, 8.0, 1.35, 16.0)
    assert got.shape == (118, 160) and (got[:, 157:] == 1).all()  # rows padded with runs that go on
    assert (want == 2).sum() > 500  # many runs, not a blank frame
    # (float32 may round a product at a tie the other way: 2 pixels of 15 million on 200 frames)
    assert (got[:, :157] != want).sum() <= 1


def test_banded_runs_takes_any_size_and_a_strided_view():
    """Empty, one-pixel and narrow images (a window at the frame's edge) give empty classes of
    their size, and a strided view (a window into a frame) the classes of its contiguous copy."""
    for h, w in ((0, 5), (5, 0), (1, 1), (2, 3), (9, 13)):
        lab, kref, wref = banded_runs(np.full((h, w, 3), 128, np.uint8), _lut(), 8.0, 1.35, 0.9, 0.55, 0.85, 0.3,
                                      0.25, 0.5)
        assert lab.shape == (h, w) and kref.shape == wref.shape == (h, w, 3) and not lab.any()
    img = np.hstack([_column((3, 9), cid, H=14) for cid in (1, 2, 3, 4)] * 5)  # 14 x 20
    view = np.repeat(img, 2, axis=1)[:, ::2]  # the same pixels, every other column of a wider frame
    assert not view.flags.c_contiguous
    got, want = _lab(view), _lab(np.ascontiguousarray(view))
    assert np.array_equal(got, want) and (got[3:9] > 0).all()


def test_the_one_call_refinement_is_the_three_calls_with_a_zero_slope_prior():
    """Without lens distortion the junctions are refined in one compiled call (refine_jobs); it
    gives what the plan, profile and assembly calls give around a lens model whose vertical
    lines are vertical, on rendered real-light views of every kind."""
    from vdock.config import Config
    from vdock.sim.accuracy import sample_views
    from vdock.sim.real_light import detector_config
    from vdock.vision import junctions
    from vdock.vision.detector import MarkerDetector

    cfg = detector_config(Config(), 1.0)
    one, three = MarkerDetector(cfg), MarkerDetector(cfg)
    three._refiner = junctions.JunctionRefiner(
        one._refiner.r_cfg, border_slope_sd=cfg.detector.border_slope_sd,
        vertical_slope=lambda u, v: np.zeros(len(u)), response=cfg.camera.response,
        strip_max_px=one._refiner.strip_max_px)
    kinds = set()
    for v in sample_views(Config(), 40, 1, light=1.0):
        a, b = one.detect(v.image), three.detect(v.image)
        assert a.kind == b.kind and a.features.as_dict() == b.features.as_dict()
        kinds.add(a.kind)
    assert {"pair", "S1", "S2"} <= kinds

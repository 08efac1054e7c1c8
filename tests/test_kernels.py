"""The compiled banding test of the coarse stage, on hand-made columns; the warm-up."""

import numpy as np

from vdock.vision.kernels import banded_runs


def _column(top_v: int, run: tuple[int, int], cid: int, below_s: int = 10, H: int = 14):
    """One-column class/saturation/value images: rows above the run at value ``top_v``, the run
    (rows run[0]..run[1]-1) of class ``cid`` at value 200, white (value 240) below."""
    cls = np.zeros((H, 1), np.uint8)
    s = np.full((H, 1), below_s, np.uint8)
    v = np.full((H, 1), 240, np.uint8)
    v[:run[0]] = top_v
    cls[run[0]:run[1]] = cid
    s[run[0]:run[1]] = 200
    v[run[0]:run[1]] = 200
    return cls, s, v


def _runs(cls, s, v):
    """(red, blue) masks of the banded runs."""
    lab = banded_runs(cls, s, v, 0.75, 90.0, 0.7)
    return lab == 1, lab == 4


def test_a_banded_run_keeps_its_class():
    for cid in (1, 2, 3, 4):
        lab = banded_runs(*_column(20, (3, 9), cid), 0.75, 90.0, 0.7)
        assert lab[:, 0].tolist() == [0, 0, 0] + [cid] * 6 + [0] * 5


def test_runs_without_the_banding_are_dropped():
    assert not _runs(*_column(200, (3, 9), 1))[0].any()  # a wall of the colour above: no black band
    assert not _runs(*_column(20, (3, 9), 1, below_s=150))[0].any()  # colour below: no white band
    assert not _runs(*_column(20, (0, 9), 1))[0].any()  # the run starts at the frame's edge
    assert not _runs(*_column(20, (3, 4), 1))[0].any()  # one row: too short



def test_columns_are_independent_and_runs_of_two_colours_split():
    a = _column(20, (3, 9), 1)
    b = _column(200, (3, 9), 4)
    cls, s, v = (np.hstack([x, y]) for x, y in zip(a, b))
    red, blue = _runs(cls, s, v)
    assert red[:, 0].sum() == 6 and not red[:, 1].any() and not blue.any()
    # red directly above blue in one column: the blue run has no black band above it
    cls, s, v = _column(20, (3, 9), 1)
    cls[6:9] = 4
    red, blue = _runs(cls, s, v)
    assert not red.any() and not blue.any()


def test_the_warm_up_loads_the_kernels_for_the_types_the_detector_passes():
    """A detection after the detector's warm-up compiles nothing more: no first-frame stall."""
    from vdock.config import Config
    from vdock.sim.renderer import Renderer
    from vdock.vision import kernels
    from vdock.vision.detector import MarkerDetector

    cfg = Config()
    det = MarkerDetector(cfg)
    names = ("banded_runs", "refine_profiles")
    before = {k: list(getattr(kernels, k).signatures) for k in names}
    assert all(before.values())
    det.detect(Renderer(cfg).render(0.0, -100.0, 1.5708, 0.0))
    det.detect(Renderer(cfg).render(0.0, -100.0, 1.5708, 0.0), window=(200, 100, 440, 300))
    assert det.detect(Renderer(cfg).render(30.0, -150.0, 1.77, 0.0)).features.B_f
    assert {k: list(getattr(kernels, k).signatures) for k in names} == before

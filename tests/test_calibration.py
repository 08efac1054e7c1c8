"""Camera intrinsics and l_set calibration (rendered boards and videos with known truth)."""

import math
import subprocess
import sys

import cv2
import numpy as np
import pytest
from clitools import cli_here

from vdock import config
from vdock.calibration.camera_info import read_camera_info
from vdock.calibration.intrinsics import Board, calibrate
from vdock.cli import main
from vdock.sim.board_renderer import BoardRenderer
from vdock.sim.nuisance import Nuisance
from vdock.sim.renderer import Renderer
from vdock.sim.rendered_source import VideoOut

K = np.array([[610.0, 0, 318.0], [0, 605.0, 244.0], [0, 0, 1]])
DIST = np.array([-0.28, 0.09, 0.001, -0.0008, 0.0])


def _check_k(k):
    for got, want in ((k[0, 0], 610), (k[1, 1], 605), (k[0, 2], 318), (k[1, 2], 244)):
        assert got == pytest.approx(want, rel=0.01)


def test_chessboard_through_the_cli(tmp_path, capsys):
    b = Board("chessboard", 7, 10, 25.0)
    d = tmp_path / "views"
    d.mkdir()
    views = list(BoardRenderer(K, DIST, (640, 480), b).random_views(16, seed=1))
    for name, img in views:
        cv2.imwrite(str(d / f"{name}.png"), img)
    cv2.imwrite(str(d / "zz_blurred.png"), cv2.GaussianBlur(views[3][1], (0, 0), 6))
    cv2.imwrite(str(d / "zz_dup.png"), views[4][1])
    out = tmp_path / "cam.yaml"
    rc = main(["calibrate", "intrinsics", "--images", str(d), "--board", "chessboard", "--rows", "7", "--cols", "10",
               "--square-mm", "25", "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "zz_blurred" in text and "rejected: blurred" in text.split("zz_blurred")[1].splitlines()[0]
    assert "near-duplicate" in text.split("zz_dup")[1].splitlines()[0]
    assert "RMS" in text and "coverage" in text
    info = read_camera_info(out)
    _check_k(info.K)
    raw = out.read_text()
    for key in ("image_width", "image_height", "camera_name", "camera_matrix", "distortion_model",
                "distortion_coefficients", "rectification_matrix", "projection_matrix"):
        assert key + ":" in raw
    # vdock's config reads it
    conf = tmp_path / "vdock.yaml"
    conf.write_text(f"camera: {{calibration_file: {out.name}}}\n")
    c = config.load(conf)
    assert c.camera.kx_px == pytest.approx(610, rel=0.01) and c.camera.distortion[0] < -0.1


def test_charuco():
    b = Board("charuco", 7, 10, 25.0)
    cal = calibrate(BoardRenderer(K, DIST, (640, 480), b).random_views(16, seed=2), b)
    assert cal.info is not None and cal.rms_px < 1.0
    _check_k(cal.info.K)
    assert all(v.error_px is not None for v in cal.views if v.used)


def _video(path, cfg, d_cm=40.0, n=40, seed=3):
    r = Renderer(cfg, seed=seed)
    rng = np.random.default_rng(seed)
    v = VideoOut(path, (640, 480), 30)
    for k in range(n):
        v.write(r.render(0, -d_cm, math.pi / 2 + math.radians(rng.uniform(-2, 2)), 0, Nuisance(noise_sigma=2, seed=k)))
    v.close()


def test_lset_from_a_rendered_video(cfg, tmp_path, capsys):
    vid = tmp_path / "at40.avi"
    _video(vid, cfg)
    conf = tmp_path / "robot.yaml"
    conf.write_text("# my robot\ndecision:\n  v_set_cm_s: 5   # slow on purpose\n  l_set_px: 80\n")
    assert main(["calibrate", "lset", "--distance-cm", "40", "--video", str(vid), "--write", str(conf)]) == 0
    text = capsys.readouterr().out
    val = float(text.split("l_set = ")[1].split(" px")[0])
    assert abs(val - 692.8 * 5 / 40) <= 0.5 and "warning" not in text
    written = conf.read_text()
    assert "# my robot" in written and "# slow on purpose" in written and "v_set_cm_s: 5" in written
    assert config.load(conf).decision.l_set_px == pytest.approx(val, abs=0.01)
    assert main(["calibrate", "lset", "--distance-cm", "30", "--video", str(vid)]) == 0  # wrong distance
    assert "warning" in capsys.readouterr().out


@pytest.mark.parametrize("args,needle", [
    (["calibrate", "lset", "--distance-cm", "40", "--video", "/no/such.mp4"], "no such file"),
    (["calibrate", "intrinsics", "--images", "/no/such/dir", "--out", "x.yaml"], "not a folder"),
    (["calibrate", "lset", "--distance-cm", "-3", "--images", "."], "--distance-cm"),
])
def test_bad_inputs(args, needle, tmp_path):
    r = cli_here(*args, cwd=tmp_path)  # in-process: refused before any work
    assert r.returncode == 2 and needle in r.stderr and r.stderr.count("\n") == 1, r.stderr


def test_lset_without_the_marker(tmp_path):
    v = VideoOut(tmp_path / "empty.avi", (640, 480), 30)
    for _ in range(10):
        v.write(np.full((480, 640, 3), 90, np.uint8))
    v.close()
    r = subprocess.run([sys.executable, "-m", "vdock.cli", "calibrate", "lset", "--distance-cm", "40", "--video",
                        str(tmp_path / "empty.avi")], capture_output=True, text=True)
    assert r.returncode == 2 and "B found" in r.stderr and r.stderr.count("\n") == 1


def _cast_views(cfg, cast):
    r = Renderer(cfg, seed=2)
    out = []
    for i, (x, y) in enumerate([(0, -60), (20, -90), (-20, -90), (10, -130), (-10, -50), (30, -110), (0, -200),
                                (-40, -160)]):
        h = math.atan2(-y, -x)
        out.append(r.render(x, y, h, 0, Nuisance(gain=0.9, cast_bgr=cast, noise_sigma=2, seed=i)))
    return out


def test_the_colour_model_needs_no_calibration_for_a_tinted_light(cfg):
    """Under a strong bluish cast (the old HSV floors found nothing there) the default classes
    find the marker with L and R: colours are judged against the marker's own bands."""
    from vdock.vision.detector import MarkerDetector
    found = [MarkerDetector(cfg).detect(img).features for img in _cast_views(cfg, (1.45, 1.0, 0.7))]
    assert all(f.B_f and f.u_L is not None and f.u_R is not None for f in found)


def _write_views(cfg, d, n):
    """The first ``n`` neutral-light views as PNGs in a new folder ``d``."""
    d.mkdir()
    for i, img in enumerate(_cast_views(cfg, (1.0, 1.0, 1.0))[:n]):
        cv2.imwrite(str(d / f"v{i}.png"), img)


def _odd_print_views(cfg):
    """Views of a print whose red came out magenta (hue 314 deg, outside the default red class)."""
    import copy
    c2 = copy.deepcopy(cfg)
    c2.benchmark.colours.red = [200.0, 30.0, 160.0]
    return _cast_views(c2, (1.0, 1.0, 1.0))


def test_colour_classes_for_an_odd_print_found_by_its_bands(cfg, tmp_path, capsys):
    """The default classes find no red, so no L and only the S1 silhouette of B, on this print;
    calibrate colours finds the marker by its band structure, fits the classes, and the config
    it writes finds B, L and R in every view."""
    from vdock.vision.detector import MarkerDetector
    views = _odd_print_views(cfg)
    dets = [MarkerDetector(cfg).detect(img) for img in views]
    assert not any(d.features.u_L is not None or d.kind == "pair" for d in dets)
    d = tmp_path / "views"
    d.mkdir()
    for i, img in enumerate(views):
        cv2.imwrite(str(d / f"v{i}.png"), img)
    conf = tmp_path / "robot.yaml"
    conf.write_text("# my robot\ndetector:\n  downsample: 2   # keep\n")
    assert main(["calibrate", "colours", "--images", str(d), "--write", str(conf)]) == 0
    out = capsys.readouterr().out
    assert "more by its bands" in out, out
    text = conf.read_text()
    assert "# my robot" in text and "# keep" in text
    tuned = config.load(conf)
    found = [MarkerDetector(tuned).detect(img).features for img in views]
    assert all(f.B_f and f.u_L is not None and f.u_R is not None for f in found)


@pytest.mark.parametrize("margin", ["90", "1000", "-1", "nan"])
def test_colours_margin_out_of_range_is_refused_and_nothing_written(cfg, tmp_path, margin):
    d = tmp_path / "views"
    _write_views(cfg, d, 3)
    conf = tmp_path / "robot.yaml"
    conf.write_text("detector:\n  downsample: 2\n")
    r = cli_here("calibrate", "colours", "--images", d, f"--margin={margin}", "--write", conf)  # in-process
    assert r.returncode == 2 and "--margin" in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert conf.read_text() == "detector:\n  downsample: 2\n"


def test_colour_class_fit():
    from vdock.calibration.colours import ColourSamples, fit_classes
    from vdock.errors import InputError
    rng = np.random.default_rng(0)

    def samples(hues):
        s = ColourSamples()
        for c, h in hues.items():
            s.add(c, np.round(rng.normal(h, 2.0, 500)) % 180, np.full(500, 0.8))
        return s

    f = fit_classes(samples({"red": 178, "yellow": 22, "green": 60, "blue": 115}), margin=8)
    assert f["red"].hue_lo > 160 and f["red"].hue_hi < 20  # wraps through 0
    assert f["red"].hue_hi < f["yellow"].hue_lo  # no overlap
    assert f["yellow"].hue_hi < f["green"].hue_lo < f["green"].hue_hi < f["blue"].hue_lo
    close = fit_classes(samples({"red": 4, "yellow": 20, "green": 60, "blue": 115}), margin=8)
    assert close["red"].hue_hi < close["yellow"].hue_lo  # overlapping spans meet half way
    with pytest.raises(InputError, match="look alike"):
        fit_classes(samples({"red": 4, "yellow": 10, "green": 60, "blue": 115}), margin=8)


@pytest.mark.parametrize("view", [np.full((480, 640, 3), 90, np.uint8),  # no marker in it
                                  np.full((1, 1, 3), 9, np.uint8)],  # too small for one (the band finder's resize)
                         ids=["grey view", "1x1 image"])
def test_colours_without_the_marker(tmp_path, view):
    """A folder of views without the marker: found in none, one line, no traceback."""
    d = tmp_path / "views"
    d.mkdir()
    cv2.imwrite(str(d / "a.png"), view)
    r = subprocess.run([sys.executable, "-m", "vdock.cli", "calibrate", "colours", "--images", str(d)],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "found in none" in r.stderr and r.stderr.count("\n") == 1, r.stderr


def test_find_by_bands_names_the_four_segments(cfg):
    """The class-free finder, on a face-on rendered view: four pieces in face order, each around
    its segment (the virtual camera's L, B, R columns lie between them)."""
    from vdock.calibration.colours import FACE_ORDER, find_by_bands
    from vdock.camera_model import VirtualCamera
    img = Renderer(cfg, seed=2).render(0, -80, math.pi / 2, 0)
    t = VirtualCamera(cfg).observe(0, -80, math.pi / 2, 0)
    p = find_by_bands(img, cfg)
    assert p is not None and list(p) == list(FACE_ORDER)
    assert p["green"][1] <= t.u_L + 3 <= p["red"][1] + 6 and p["red"][1] <= t.u_B + 3
    assert p["blue"][0] <= t.u_B + 3 and p["blue"][1] <= t.u_R + 3 <= p["yellow"][1]


def test_colours_that_find_fewer_views_are_not_written(cfg, tmp_path, monkeypatch, capsys):
    """The command's guard: classes fitted off the marker's hues (here a fit that returns blue's
    range shifted onto nothing) find it in fewer views than the current ones: refused in one line,
    the config file byte for byte unchanged."""
    import vdock.calibration.colours as colours
    d = tmp_path / "views"
    _write_views(cfg, d, 4)
    conf = tmp_path / "robot.yaml"
    conf.write_text("detector:\n  downsample: 2   # mine\n")
    fit = colours.fit_classes

    def off(s, margin=8.0, min_samples=30):
        out = fit(s, margin, min_samples)
        out["blue"].hue_lo, out["blue"].hue_hi = 150.0, 152.0  # blue is found nowhere now
        out["red"].hue_lo, out["red"].hue_hi = 60.0, 61.0
        return out

    monkeypatch.setattr(colours, "fit_classes", off)
    assert main(["calibrate", "colours", "--images", str(d), "--write", str(conf)]) == 2
    err = capsys.readouterr().err
    assert "not written" in err and "is unchanged" in err and err.count("\n") == 1, err
    assert conf.read_text() == "detector:\n  downsample: 2   # mine\n"

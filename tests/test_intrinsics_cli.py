"""``vdock calibrate intrinsics`` as a user runs it: board sizes given either way, circle grids,
wrong sizes refused with their likely cause, outputs checked before the calibration runs."""

import cv2
import numpy as np
import pytest
from clitools import cli, cli_here, digest, make_read_only, refused, undo_read_only

from vdock.calibration.camera_info import read_camera_info
from vdock.calibration.intrinsics import Board
from vdock.sim.board_renderer import BoardRenderer

K = np.array([[610.0, 0, 318.0], [0, 605.0, 244.0], [0, 0, 1]])
DIST = np.array([-0.28, 0.09, 0.001, -0.0008, 0.0])


def _write_views(folder, board, n=10, seed=1):
    folder.mkdir()
    for name, img in BoardRenderer(K, DIST, (640, 480), board).random_views(n, seed=seed):
        cv2.imwrite(str(folder / f"{name}.png"), img)
    return folder


@pytest.fixture(scope="module")
def chessboard(tmp_path_factory):
    """Views of OpenCV's classic board: 10 x 7 squares, 9 x 6 inner corners."""
    return _write_views(tmp_path_factory.mktemp("cal") / "views", Board("chessboard", 7, 10, 25.0))


def _check_k(path):
    k = read_camera_info(path).K
    for got, want in ((k[0, 0], 610), (k[1, 1], 605), (k[0, 2], 318), (k[1, 2], 244)):
        assert got == pytest.approx(want, rel=0.01)


def test_size_in_inner_corners_as_opencv_and_ros_give_it(chessboard, tmp_path):
    out = tmp_path / "new" / "cam.yaml"  # a folder that does not exist yet
    r = cli("calibrate", "intrinsics", "--images", chessboard, "--size", "9x6", "--square-mm", "25", "--out", out)
    assert r.returncode == 0, r.stderr
    assert "10x7 squares (9x6 inner corners)" in r.stdout
    _check_k(out)


@pytest.mark.parametrize("size,needle", [
    (["--rows", "8", "--cols", "6"], "usable views"),  # the board matches one view: was a TypeError
    (["--rows", "4", "--cols", "4"], "RMS"),  # matches every view as some part of the board: garbage K
    (["--size", "4x3"], "RMS"),
])
def test_wrong_board_sizes_are_refused_with_the_likely_cause(chessboard, tmp_path, size, needle):
    out = tmp_path / "cam.yaml"
    r = cli("calibrate", "intrinsics", "--images", chessboard, *size, "--out", out)
    refused(r, needle)
    assert "board size" in r.stderr and "--size" in r.stderr
    assert not out.exists()


@pytest.mark.parametrize("kind,size,spacing", [("circles", "7x5", "30"), ("acircles", "4x11", "20")])
def test_circle_grids(tmp_path, kind, size, spacing):
    c, r = (int(x) for x in size.split("x"))
    views = _write_views(tmp_path / "views", Board.from_pattern(kind, c, r, float(spacing)))
    out = tmp_path / "cam.yaml"
    res = cli("calibrate", "intrinsics", "--images", views, "--board", kind, "--size", size, "--square-mm", spacing,
              "--out", out)
    assert res.returncode == 0, res.stderr
    _check_k(out)


def test_mixed_image_sizes_are_refused(chessboard, tmp_path):
    d = tmp_path / "mixed"
    d.mkdir()
    for p in sorted(chessboard.iterdir())[:6]:
        cv2.imwrite(str(d / p.name), cv2.imread(str(p)))
    cv2.imwrite(str(d / "zz_big.png"), cv2.resize(cv2.imread(str(p)), (800, 600)))
    refused(cli("calibrate", "intrinsics", "--images", d, "--out", tmp_path / "cam.yaml"), "zz_big.png is 800x600")


def test_out_is_checked_before_the_calibration(chessboard, tmp_path):
    conf = tmp_path / "robot.yaml"
    conf.write_text("decision: {l_set_px: 86.6}\n")
    before = digest(conf)
    args = ["calibrate", "intrinsics", "--images", chessboard]
    for out, needle in ((conf, "exists; add --force"), (tmp_path, "is a folder"),
                        (conf / "cam.yaml", "is a file, not a folder"),
                        (chessboard / "view00.png", "is an input")):
        r = cli_here(*args, "--out", out, "--force" if out.suffix == ".png" else "--size=9x6")
        refused(r, needle)
        assert r.stdout == ""  # refused before any view was looked at
    r = cli_here(*args, "--config", conf, "--out", conf, "--force")
    refused(r, "is an input")
    assert digest(conf) == before


def test_out_in_a_read_only_folder(chessboard, tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    if not make_read_only(ro):
        undo_read_only(ro)
        pytest.skip("cannot make a read-only folder here")
    try:
        r = cli_here("calibrate", "intrinsics", "--images", chessboard, "--out", ro / "cam.yaml")
        refused(r, "cannot write")
        assert r.stdout == ""
    finally:
        undo_read_only(ro)


@pytest.mark.parametrize("extra,needle", [
    (["--rows", "3"], "at least 4 squares"),
    (["--size", "1000x1000"], "the board has at most 101 squares (100 inner corners) each way"),
    (["--board", "circles", "--size", "4x1000"], "the board has at most 100 circles each way"),
    (["--square-mm", "nan"], "--square-mm"),
    (["--square-mm", "inf"], "--square-mm"),
    (["--size", "9x6", "--rows", "7"], "either as --size"),
    (["--size", "nine"], "--size"),
    (["--board", "circles"], "--size"),
    (["--max-rms-px", "nan"], "--max-rms-px"),
])
def test_bad_board_arguments(chessboard, tmp_path, extra, needle):
    refused(cli_here("calibrate", "intrinsics", "--images", chessboard, *extra, "--out", tmp_path / "c.yaml"), needle)


@pytest.mark.parametrize("sub", [["intrinsics", "--out", "c.yaml"], ["lset", "--distance-cm", "40"],
                                 ["colours"]])
def test_frames_zero(tmp_path, sub):
    vid = tmp_path / "v.avi"
    vid.write_bytes(b"")
    refused(cli_here("calibrate", sub[0], "--video", vid, "--frames", "0", *sub[1:], cwd=tmp_path), "--frames")

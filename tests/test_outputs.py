"""Nothing a user has is lost: outputs that exist are refused unless --force, inputs are never
outputs, unwritable places are refused before any work, writes keep symlinks and modes.

The refusals, and a command run again in the same test, run in-process (``cli_here``); each
test's first run that writes, and the refusal of a video name no writer takes, are real ``vdock``
processes."""

import math
import os
import stat

import cv2
import pytest
from clitools import cli, cli_here, digest, make_read_only, marker_clip, refused, snapshot, undo_read_only

from vdock.config import Config
from vdock.sim.nuisance import Nuisance
from vdock.sim.renderer import Renderer


@pytest.fixture
def read_only(tmp_path):
    d = tmp_path / "ro"
    d.mkdir()
    (d / "kept.txt").write_text("mine\n")
    if not make_read_only(d):
        undo_read_only(d)
        pytest.skip("cannot make a read-only folder here")
    yield d
    undo_read_only(d)


@pytest.fixture(scope="module")
def marker_video(tmp_path_factory):
    """Eight frames of the marker 40 cm in front of the entrance."""
    return marker_clip(tmp_path_factory.mktemp("video") / "at40.avi")


# --- vdock video ----------------------------------------------------------------------------------

@pytest.mark.parametrize("flag", ["--out", "--csv"])
def test_video_never_writes_over_its_input(marker_video, flag):
    before = digest(marker_video)
    refused(cli_here("video", marker_video, flag, marker_video, "--force"), "is an input")
    assert digest(marker_video) == before


def test_video_outputs_exist_folder_read_only(marker_video, tmp_path, read_only):
    csv = tmp_path / "f.csv"
    csv.write_text("precious\n")
    refused(cli_here("video", marker_video, "--csv", csv), "exists; add --force")
    assert csv.read_text() == "precious\n"
    refused(cli_here("video", marker_video, "--csv", tmp_path), "is a folder")
    refused(cli_here("video", marker_video, "--csv", csv / "x.csv", "--force"), "is a file, not a folder")
    refused(cli_here("video", marker_video, "--csv", read_only / "f.csv"), "cannot write")
    refused(cli_here("video", marker_video, "--csv", tmp_path / "a.avi", "--out", tmp_path / "a.avi"), "same file")
    r = cli("video", marker_video, "--csv", csv, "--force")
    assert r.returncode == 0, r.stderr
    assert csv.read_text().startswith("frame,") and len(csv.read_text().splitlines()) == 9
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporary left


# --- run folders: sim, run ------------------------------------------------------------------------

def test_sim_refuses_an_earlier_run_and_force_does_not_mix_runs(tmp_path):
    out = tmp_path / "o"
    assert cli("sim", "--camera", "analytic", "--start=10,-110,95", "--out", out).returncode == 0
    (out / "notes.txt").write_text("mine\n")
    before = snapshot(out)
    assert {"log.csv", "summary.json", "trajectory.png"} <= set(before)
    refused(cli_here("sim", "--camera", "analytic", "--start=10,-110,95", "--out", out, "--no-plots"), "--force")
    assert snapshot(out) == before
    r = cli_here("sim", "--camera", "analytic", "--start=-10,-110,85", "--out", out, "--no-plots", "--force")
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["log.csv", "notes.txt", "summary.json"]  # old plots gone
    assert (out / "notes.txt").read_text() == "mine\n"


def test_run_folders_in_unwritable_places(tmp_path, read_only):
    afile = tmp_path / "afile"
    afile.write_text("x")
    refused(cli_here("sim", "--camera", "analytic", "--out", read_only / "o"), "cannot write")
    refused(cli_here("sim", "--camera", "analytic", "--out", afile / "o"), "is a file, not a folder")
    (tmp_path / "dangling").symlink_to(tmp_path / "gone")
    refused(cli_here("eval", "--runs", "1", "--out", tmp_path / "dangling"), f"is a symlink to {tmp_path / 'gone'}, which")
    refused(cli_here("sim", "--out", tmp_path / "o", "--record", read_only / "rec"), "--record")
    refused(cli_here("sim", "--out", tmp_path / "o2", "--record", afile), "--record")
    refused(cli_here("run", "--backend", "sim", "--fast", "--out", tmp_path / "o3", "--record", read_only / "rec"),
            "--record")


def test_run_record_keeps_an_earlier_recording(tmp_path):
    rec = tmp_path / "field1.mcap"
    rec.write_bytes(b"an earlier field recording")
    before = digest(rec)
    refused(cli_here("run", "--backend", "sim", "--fast", "--out", tmp_path / "o", "--record", rec), "--record")
    refused(cli_here("sim", "--out", tmp_path / "o2", "--record", rec), "--record")
    assert digest(rec) == before
    assert not (tmp_path / "o").exists()  # refused before the run folder or any device


# --- detect --annotate ----------------------------------------------------------------------------

def _images(tmp_path):
    r = Renderer(Config(), seed=2)
    img = r.render(0, -80, math.pi / 2, 0)
    (tmp_path / "sub").mkdir()
    paths = [tmp_path / "a.png", tmp_path / "a.jpg", tmp_path / "sub" / "a.png"]
    for p in paths:
        cv2.imwrite(str(p), img)
    return paths


def test_detect_annotates_same_named_inputs_apart(tmp_path):
    paths = _images(tmp_path)
    ann = tmp_path / "ann"
    r = cli("detect", *paths, "--annotate", ann)
    assert r.returncode == 0, r.stderr
    names = sorted(p.name for p in ann.iterdir())
    assert names == ["a_jpg_det.png", "a_png_det.png", "sub_a_png_det.png"]
    assert all(cv2.imread(str(ann / n)) is not None for n in names)
    before = snapshot(ann)
    refused(cli_here("detect", *paths, "--annotate", ann), "exists; add --force")
    assert snapshot(ann) == before
    assert cli_here("detect", *paths, "--annotate", ann, "--force").returncode == 0
    # annotating a folder into itself: an output may never be an input
    one = tmp_path / "one"
    one.mkdir()
    cv2.imwrite(str(one / "b.png"), cv2.imread(str(paths[0])))
    assert cli_here("detect", one, "--annotate", one).returncode == 0
    refused(cli_here("detect", one, "--annotate", one, "--force"), "is an input")


def test_detect_refuses_an_unwritable_annotate_folder_up_front(tmp_path, read_only):
    paths = _images(tmp_path)
    r = cli_here("detect", *paths, "--annotate", read_only)
    refused(r, "cannot write")
    assert r.stdout == ""  # refused before any image
    refused(cli_here("detect", *paths, "--annotate", paths[0] / "ann"), "is a file, not a folder")
    refused(cli_here("detect", *paths, "--annotate", paths[0]), "not a folder")


# --- marker, view --render ------------------------------------------------------------------------

def test_marker_out(tmp_path):
    out = tmp_path / "m.svg"
    assert cli("marker", "--out", out).returncode == 0
    refused(cli_here("marker", "--out", out), "exists; add --force")
    refused(cli_here("marker", "--out", tmp_path), "")  # a folder (no .pdf/.svg name)
    d = tmp_path / "d.svg"
    d.mkdir()
    refused(cli_here("marker", "--out", d), "is a folder")
    refused(cli_here("marker", "--out", out / "m.pdf"), "is a file, not a folder")
    # --force through a symlink: the link stays, its target is replaced, its mode kept
    target = tmp_path / "real.svg"
    target.write_text("old")
    target.chmod(0o600)
    link = tmp_path / "link.svg"
    link.symlink_to(target)
    assert cli_here("marker", "--out", link, "--force").returncode == 0
    assert link.is_symlink() and target.read_text().lstrip().startswith("<?xml")
    assert stat.S_IMODE(target.stat().st_mode) == 0o600


def test_view_render(tmp_path):
    out = tmp_path / "v.png"
    out.write_bytes(b"a photo of mine")
    refused(cli_here("view", "--pose=0,-60,90", "--render", out), "exists; add --force")
    assert out.read_bytes() == b"a photo of mine"
    assert cli("view", "--pose=0,-60,90", "--render", out, "--force").returncode == 0
    assert cv2.imread(str(out)).shape == (480, 640, 3)


# --- calibrate lset / colours --write ---------------------------------------------------------------

def test_lset_write_targets(marker_video, tmp_path):
    conf = tmp_path / "robot.yaml"
    conf.write_text("# mine\ndecision: {v_set_cm_s: 5}\n")
    refused(cli_here("calibrate", "lset", "--distance-cm", "40", "--video", marker_video, "--write", tmp_path),
            "is a folder")
    binary = tmp_path / "blob.yaml"
    binary.write_bytes(bytes(range(256)))
    refused(cli_here("calibrate", "lset", "--distance-cm", "40", "--video", marker_video, "--write", binary),
            "not a text file")
    assert binary.read_bytes() == bytes(range(256))
    refused(cli_here("calibrate", "lset", "--distance-cm", "40", "--video", marker_video, "--write", marker_video),
            "is an input")
    for bad in ("inf", "nan", "-3", "0"):
        refused(cli_here("calibrate", "lset", "--distance-cm", bad, "--video", marker_video, "--write", conf),
                "--distance-cm")
    # into a folder that does not exist yet: created
    new = tmp_path / "new" / "robot.yaml"
    r = cli("calibrate", "lset", "--distance-cm", "40", "--video", marker_video, "--write", new)
    assert r.returncode == 0, r.stderr
    assert "l_set_px:" in new.read_text()


def test_lset_write_through_a_symlink_keeps_link_and_mode(marker_video, tmp_path):
    real = tmp_path / "configs" / "robot.yaml"
    real.parent.mkdir()
    real.write_text("# my robot\ndecision:\n  l_set_px: 80   # old\n")
    real.chmod(0o600)
    link = tmp_path / "robot.yaml"
    link.symlink_to(real)
    r = cli("calibrate", "lset", "--distance-cm", "40", "--video", marker_video, "--write", link)
    assert r.returncode == 0, r.stderr
    assert link.is_symlink() and os.readlink(link) == str(real)
    text = real.read_text()
    assert "# my robot" in text and "l_set_px: 80 " not in text
    assert stat.S_IMODE(real.stat().st_mode) == 0o600
    assert sorted(p.name for p in real.parent.iterdir()) == ["robot.yaml"]


def _colour_views(folder):
    """Near views in good light and one far, dark view: classes fitted mostly on the near views
    (their value floor) lose the dark one."""
    folder.mkdir()
    r = Renderer(Config(), seed=2)
    for i, (x, y) in enumerate([(0, -45), (8, -50), (-8, -50), (5, -55), (-5, -45), (0, -60)]):
        cv2.imwrite(str(folder / f"near{i}.png"),
                    r.render(x, y, math.atan2(-y, -x), 0, Nuisance(noise_sigma=1, seed=i)))
    for k, gain in enumerate([0.35, 0.5]):
        cv2.imwrite(str(folder / f"far{k}.png"),
                    r.render(0, -250, math.pi / 2, 0, Nuisance(gain=gain, noise_sigma=1, seed=9)))


def test_colours_margin_out_of_range_leaves_the_config(tmp_path):
    d = tmp_path / "views"
    _colour_views(d)
    conf = tmp_path / "robot.yaml"
    conf.write_text("detector:\n  red: {hue_lo: 170, hue_hi: 10}   # works\n")
    before = digest(conf)
    for bad in ("90", "1000", "-1", "nan", "inf"):
        refused(cli_here("calibrate", "colours", "--images", d, "--margin", bad, "--write", conf), "--margin")
    assert digest(conf) == before


def test_a_video_name_no_writer_takes_is_refused_first(tmp_path):
    """sim --video x.txt: one line naming the user's file (not a temporary one), before the run
    folder is made."""
    r = cli("sim", "--no-plots", "--out", tmp_path / "o", "--video", tmp_path / "x.txt", "--start=0,-60,90")
    refused(r, "x.txt: name it .mp4 or .avi")
    assert ".tmp" not in r.stderr and not (tmp_path / "o").exists()

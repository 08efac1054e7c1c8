"""vdock video on recorded files; record and replay."""

import math
import subprocess
import sys

import cv2
import numpy as np
from clitools import cli_here

from vdock.cli import main
from vdock.runlog import read_rows
from vdock.sim.nuisance import Nuisance
from vdock.sim.renderer import Renderer
from vdock.sim.rendered_source import VideoOut
from vdock.sim.virtual_camera import VirtualCamera


def _approach(cfg, path, n=90):
    """A robot driving from 300 cm to 40 cm in front of the entrance, with a little weave."""
    r, vc = Renderer(cfg, seed=9), VirtualCamera(cfg)
    v = VideoOut(path, (640, 480), 30)
    visible = []
    for k in range(n):
        d = 300 - (260 * k) / (n - 1)
        x = 15 * math.sin(k / 9)
        h = math.atan2(d, -x) + math.radians(6 * math.sin(k / 5))
        v.write(r.render(x, -d, h, 0, Nuisance(noise_sigma=2, seed=k)))
        visible.append(vc.observe(x, -d, h, 0).B_f)
    v.close()
    return visible


def test_video_csv_annotated_and_summary(cfg, tmp_path, capsys):
    vid = tmp_path / "approach.mp4"
    visible = _approach(cfg, vid)
    out, csv = tmp_path / "ann.mp4", tmp_path / "f.csv"
    assert main(["video", str(vid), "--out", str(out), "--csv", str(csv)]) == 0
    text = capsys.readouterr().out
    assert "90 frames" in text and "B found in" in text and "ms per frame" in text
    rows = read_rows(csv)
    assert len(rows) == 90 and [int(r["frame"]) for r in rows] == list(range(90))
    found = [r["B_f"] == 1 for r, vis in zip(rows, visible) if vis]
    assert sum(found) >= 0.95 * len(found)
    assert {"state", "v_cmd_cm_s", "w_cmd_rad_s", "servo_cmd_deg", "L_found", "R_found"} <= set(rows[0])
    cap = cv2.VideoCapture(str(out))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 90 and cap.read()[0]


def test_bad_videos(tmp_path):
    junk = tmp_path / "junk.mp4"
    junk.write_text("this is not a video")
    good = tmp_path / "good.avi"
    v = VideoOut(good, (640, 480), 30)
    rng = np.random.default_rng(0)
    for _ in range(40):
        v.write((rng.random((480, 640, 3)) * 255).astype(np.uint8))
    v.close()
    cut = tmp_path / "cut.avi"
    data = good.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    for path, needle in ((tmp_path / "missing.mp4", "no such file"), (junk, "not a readable video"),
                         (cut, "truncated"), (tmp_path, "is a folder")):
        if not path.is_file():  # missing, a folder: refused before any decoding, in-process
            r = cli_here("video", path)
        else:  # a real process: what the decoder says on stderr counts
            r = subprocess.run([sys.executable, "-m", "vdock.cli", "video", str(path)], capture_output=True, text=True)
        assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr, (path, r.stderr)
        assert r.stderr.strip().count("\n") == 0


def test_record_then_replay(tmp_path, near_docking, near_replay):
    rec = near_docking["mcap"]  # `vdock sim --record` of a rendered docking from 110 cm (conftest)
    r = near_replay  # `vdock replay` of it
    assert r.returncode == 0 and "no differences" in r.stdout, r.stdout + r.stderr
    alt = tmp_path / "alt.yaml"
    import re
    from mcap.reader import make_reader
    with open(rec, "rb") as fh:
        text = next(a for a in make_reader(fh).iter_attachments() if a.name == "config.yaml").data.decode()
    alt.write_text(re.sub(r"edge_halfwidth_px: \d+", "edge_halfwidth_px: 3", text))
    assert alt.read_text() != text
    r = cli_here("replay", rec, "--config", alt)  # the second replay in-process
    assert r.returncode == 1 and "features differ in" in r.stdout and "cycle " in r.stdout


def test_record_from_vdock_run(tmp_path):
    sc = tmp_path / "near.yaml"
    sc.write_text("start: [0, -100, 90]\n")
    rec = tmp_path / "rec.mcap"
    assert main(["run", "--backend", "sim", "--fast", "--scenario", str(sc), "--out", str(tmp_path / "o"),
                 "--record", str(rec)]) == 0
    r = subprocess.run([sys.executable, "-m", "vdock.cli", "replay", str(rec)], capture_output=True, text=True)
    assert r.returncode == 0 and "no differences" in r.stdout, r.stdout


def test_replay_of_a_non_recording(tmp_path):
    r = subprocess.run([sys.executable, "-m", "vdock.cli", "replay", str(tmp_path)], capture_output=True, text=True)
    assert r.returncode == 2 and "not a recording" in r.stderr and r.stderr.count("\n") == 1


def test_video_record_then_replay(cfg, tmp_path):
    """vdock video's recording replays with its own (open-loop) control: no differences."""
    vid = tmp_path / "approach.mp4"
    _approach(cfg, vid, n=40)
    rec = tmp_path / "v.mcap"
    assert main(["video", str(vid), "--record", str(rec), "--live", "127.0.0.1:0", "--live-speed", "0"]) == 0
    r = subprocess.run([sys.executable, "-m", "vdock.cli", "replay", str(rec)], capture_output=True, text=True)
    assert r.returncode == 0 and "40 cycles replayed: no differences" in r.stdout, r.stdout + r.stderr

import json
import math
import subprocess
import sys

import cv2

from vdock.cli import main
from vdock.sim.renderer import Renderer


def test_detect_images_and_folders(cfg, tmp_path, capsys):
    r = Renderer(cfg, seed=2)
    d = tmp_path / "imgs"
    d.mkdir()
    cv2.imwrite(str(d / "a.png"), r.render(0, -80, math.pi / 2, 0))
    cv2.imwrite(str(d / "b.jpg"), r.render(0, -80, -math.pi / 2, 0))  # facing away: nothing
    (tmp_path / "junk.png").write_bytes(b"not an image")
    rc = main(["detect", str(d), str(tmp_path / "junk.png"), str(tmp_path / "missing.png"),
               "--annotate", str(tmp_path / "ann")])
    out, err = capsys.readouterr()
    lines = [json.loads(x) for x in out.splitlines()]
    assert rc == 2 and len(lines) == 2
    a, b = lines
    assert a["B_f"] and abs(a["u_B"] - 320) < 0.5 and abs(a["dl"] - 692.8 * 5 / 80) < 0.5
    assert set(a["vertices"]) == {"L", "B", "R"} and a["vertices"]["L"] is not None
    assert not b["B_f"] and b["u_B"] is None and b["vertices"]["B"] is None
    assert "junk.png: not a readable image" in err and "missing.png: no such file" in err
    assert (tmp_path / "ann" / "a_det.png").exists()


def test_view_render_and_marker(tmp_path):
    assert main(["view", "--pose=0,-60,90", "--render", str(tmp_path / "v.png"), "--json"]) == 0
    assert cv2.imread(str(tmp_path / "v.png")).shape == (480, 640, 3)
    assert main(["marker", "--out", str(tmp_path / "m.pdf")]) == 0
    assert (tmp_path / "m.pdf").read_bytes()[:4] == b"%PDF"
    assert main(["marker", "--out", str(tmp_path / "m.svg")]) == 0
    svg = (tmp_path / "m.svg").read_text()
    assert 'width="841.889764pt"' in svg  # A4 landscape, 1:1
    r = subprocess.run([sys.executable, "-m", "vdock.cli", "marker", "--out", str(tmp_path / "m.png")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.count("\n") == 1


def test_sim_rendered_docks_and_writes_video(tmp_path, capsys):
    rc = main(["sim", "--scenario", "sim1", "--out", str(tmp_path), "--video", str(tmp_path / "v.mp4"),
               "--no-plots"])
    assert rc == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["camera"] == "rendered" and s["docked"]
    assert abs(s["final_pose"]["x_cm"]) <= 1 and abs(s["final_pose"]["heading_deg"] - 90) <= 2
    v = s["vision"]  # frames read by tracking, window searches and full-frame searches
    assert v["tracked"] > 0 and v["window"] > 0 and v["tracked"] + v["window"] + v["full_frame"] == s["cycles"]
    assert "frames tracked from the last" in capsys.readouterr().out
    cap = cv2.VideoCapture(str(tmp_path / "v.mp4"))
    n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    ok, frame = cap.read()
    assert ok and frame.shape == (480, 640, 3) and n == s["cycles"]


def test_sim2_rendered_docks(cfg):
    from vdock.sim.rendered_source import RenderedSource
    from vdock.sim.runner import simulate
    from vdock.sim.scenario import builtin
    res = simulate(cfg, builtin("sim2"), RenderedSource(cfg), "rendered")
    f = res.summary()["final_pose"]
    assert res.docked and abs(f["x_cm"]) <= 1 and abs(f["heading_deg"] - 90) <= 2
    # the tracker predicts through up to 3 missed frames, then B is lost: Blind after the drag
    assert any(s == "Blind" and 21.9 <= t <= 22.4 for s, t in res.states)
    assert any(r["state"] == "Adistance" for r in res.rows if 9.4 <= r["t_s"] <= 10.5)


def test_detect_explain_names_the_rejecting_stage_and_writes_the_masks(cfg, tmp_path, capsys):
    """--explain: a found marker's candidate reads "accepted"; with no marker, the stage that
    rejected everything is named; a wall of blue under a dark blob is a silhouette candidate
    without its yellow.  --masks writes the coarse classes with the banding."""
    import numpy as np
    r = Renderer(cfg, seed=2)
    d = tmp_path / "imgs"
    d.mkdir()
    cv2.imwrite(str(d / "a.png"), r.render(0, -80, math.pi / 2, 0))
    cv2.imwrite(str(d / "b.png"), np.full((480, 640, 3), 128, np.uint8))
    lone = np.full((480, 640, 3), 128, np.uint8)
    cv2.rectangle(lone, (300, 150), (340, 199), (20, 20, 20), -1)
    cv2.rectangle(lone, (300, 200), (340, 239), (200, 60, 30), -1)
    cv2.rectangle(lone, (300, 240), (340, 279), (240, 240, 240), -1)
    cv2.imwrite(str(d / "c.png"), lone)
    assert main(["detect", str(d), "--explain", "--masks", str(tmp_path / "m")]) == 0
    a, b, c = (json.loads(x) for x in capsys.readouterr().out.splitlines())
    assert a["B_f"] and any(x.endswith("accepted") for x in a["explain"])
    assert not b["B_f"] and any("no red or blue segment" in x for x in b["explain"])
    assert not c["B_f"] and any("S1 candidate" in x and "yellow" in x for x in c["explain"]), c["explain"]
    m = cv2.imread(str(tmp_path / "m" / "a_classes.png"))
    assert m.shape == (240, 640, 3) and (m[:, 320:] == (255, 0, 0)).all(axis=2).any()  # blue with banding


def test_detect_on_images_too_small_for_the_marker(tmp_path, capsys):
    """1x1, 1x640 and 480x1 images: no marker, no traceback (the coarse resize had nothing to do)."""
    import numpy as np
    for i, (h, w) in enumerate([(1, 1), (1, 640), (480, 1), (10, 10)]):
        cv2.imwrite(str(tmp_path / f"s{i}.png"), np.full((h, w, 3), 200, np.uint8))
    assert main(["detect", str(tmp_path), "--explain", "--masks", str(tmp_path / "m")]) == 0
    recs = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert len(recs) == 4 and not any(r["B_f"] for r in recs)
    assert cv2.imread(str(tmp_path / "m" / "s0_classes.png")).shape == (1, 2, 3)  # its own, empty classes

import json
import subprocess
import sys

import pytest
from clitools import cli_here

from vdock.cli import main
from vdock.runlog import read_rows


def test_sim_writes_log_summary_plots(tmp_path, capsys):
    rc = main(["sim", "--camera", "analytic", "--out", str(tmp_path)])
    assert rc == 0
    out = capsys.readouterr().out
    assert "Blind" in out and "Parking" in out and "docked at" in out
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["docked"] is True and s["t_docked_s"] > 30
    assert set(s["final_pose"]) == {"x_cm", "y_cm", "heading_deg"}
    assert [x["state"] for x in s["states"]][:3] == ["Blind", "Aiming", "Adistance"]
    rows = read_rows(tmp_path / "log.csv")
    assert len(rows) == s["cycles"] and rows[0]["state"] == "Blind"
    for k in ("t_s", "x_cm", "servo_deg", "u_B", "dl", "v_cmd_cm_s", "w_cmd_rad_s"):
        assert k in rows[0]
    for p in ("trajectory.png", "states.png", "features.png"):
        assert (tmp_path / p).read_bytes()[:4] == b"\x89PNG"


def test_sim_start_and_scenario_file(tmp_path, capsys):
    sc = tmp_path / "s.yaml"
    sc.write_text("name: kick\nstart: [100, -200, 90]\nevents:\n  - {t_s: 3, rotate_deg: 10}\n")
    assert main(["sim", "--camera", "analytic", "--scenario", str(sc), "--out", str(tmp_path / "a"),
                 "--no-plots"]) == 0
    assert main(["sim", "--camera", "analytic", "--start=-80,-150,45", "--out", str(tmp_path / "b"),
                 "--no-plots"]) == 0
    rows = read_rows(tmp_path / "b" / "log.csv")
    assert rows[0]["x_cm"] == -80 and rows[0]["heading_deg"] == 45


def test_view_json(capsys):
    assert main(["view", "--pose=0,-40,90", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["u_B"] == pytest.approx(320) and d["dl"] == pytest.approx(86.6) and d["area"] == "S3"
    assert main(["view", "--pose=150,-60,158", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["area"] == "S1" and d["u_L"] is None and d["B_f"] is True
    assert main(["view", "--pose=0,-100,-90", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["B_f"] is False and d["u_B"] is None and d["dl"] is None


@pytest.mark.parametrize("args,needle", [
    (["sim", "--start=1,2"], "--start"),
    (["sim", "--start=a,b,c"], "--start"),
    (["sim", "--scenario", "nope"], "nope"),
    (["sim", "--camera", "fisheye"], "--camera"),
    (["view"], "--pose"),
    (["view", "--pose=0,0,0", "--servo", "x"], "--servo"),
    (["sim", "--config", "/no/such.yaml"], "no such file"),
    (["bogus"], "bogus"),
])
def test_bad_arguments_one_line_exit_2(args, needle, tmp_path):
    r = cli_here(*args, *(["--out", tmp_path] if args[0] == "sim" else []), cwd=tmp_path)  # in-process
    assert r.returncode == 2, r.stderr
    assert needle in r.stderr and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr


def test_bad_scenario_file(tmp_path):
    sc = tmp_path / "s.yaml"
    sc.write_text("start: [1, 2]\n")
    r = subprocess.run([sys.executable, "-m", "vdock.cli", "sim", "--scenario", str(sc), "--out", str(tmp_path)],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "start" in r.stderr and r.stderr.count("\n") == 1

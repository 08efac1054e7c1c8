"""``vdock sweep``: a grid of config overrides, each point an evaluation; ranked, plotted, resumable."""

import csv
import json
import os

import pytest

from clitools import cli, cli_here, digest, refused, snapshot
from vdock.config import Config
from vdock.errors import VdockError
from vdock.sim.evaluation import EvalSettings, report, run_many
from vdock.sweep import build_points, check_keys_matter, parse_set, rank_key, ranked

GRID = ["--set", "decision.pid_w.kp=0.003,0.008", "--set", "failure.max_retries=1,2", "--runs", "4", "--seed", "2"]


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_grid_ranked_plotted_and_resumed(tmp_path):
    out = tmp_path / "sw"
    r = cli("sweep", *GRID, "--jobs", "2", "--out", out)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "4 points x 4 runs: 4 computed, 0 reused" in r.stdout
    rows = _rows(out / "results.csv")
    assert [int(x["rank"]) for x in rows] == [1, 2, 3, 4]
    assert {(x["decision.pid_w.kp"], x["failure.max_retries"]) for x in rows} == \
        {("0.003", "1"), ("0.003", "2"), ("0.008", "1"), ("0.008", "2")}
    res = json.loads((out / "results.json").read_text())
    keys = [rank_key(p["report"]) for p in res["points"]]
    assert keys == sorted(keys)
    # each point is the evaluation of its own config: the point kp=0.008, max_retries=1 run directly
    cfg = Config()
    cfg.decision.pid_w.kp, cfg.failure.max_retries = 0.008, 1
    direct = report(run_many(cfg, EvalSettings(), 4, seed=2))
    point = next(p for p in res["points"] if p["overrides"] == {"decision.pid_w.kp": 0.008, "failure.max_retries": 1})
    assert point["report"] == direct
    assert {p["report"]["time_s"]["median"] for p in res["points"]} != {direct["time_s"]["median"]}  # kp matters
    for png in ("sweep_decision.pid_w.kp.png", "sweep_failure.max_retries.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(list((out / "points").glob("*.json"))) == 4 and len(list((out / "points").glob("*.csv"))) == 4

    # the same sweep again: nothing recomputed, the points untouched
    before = {p.name: digest(p) for p in (out / "points").iterdir()}
    again = cli_here("sweep", *GRID, "--out", out)  # the reruns in-process
    assert again.returncode == 0, again.stderr[-2000:]
    assert "0 computed, 4 reused" in again.stdout
    assert {p.name: digest(p) for p in (out / "points").iterdir()} == before
    assert json.loads((out / "results.json").read_text()) == res

    # interrupted after 3 points (one point's JSON missing): only that one is run again
    missing = out / "points" / f"{point['id']}.json"
    missing.unlink()
    resumed = cli_here("sweep", *GRID, "--out", out)
    assert resumed.returncode == 0 and "1 computed, 3 reused" in resumed.stdout, resumed.stdout
    assert json.loads(missing.read_text())["report"] == direct


def test_another_sweep_needs_force_and_keeps_shared_points_and_other_files(tmp_path):
    out = tmp_path / "sw"
    first = ["--set", "decision.pid_w.kp=0.003,0.008", "--runs", "3"]
    assert cli("sweep", *first, "--out", out).returncode == 0
    (out / "notes.txt").write_text("mine")
    old = snapshot(out)
    second = ["--set", "decision.pid_w.kp=0.008,0.005", "--runs", "3"]
    refused(cli_here("sweep", *second, "--out", out), "holds another sweep (2 points over decision.pid_w.kp)")
    assert snapshot(out) == old
    r = cli_here("sweep", *second, "--out", out, "--force")
    assert r.returncode == 0 and "1 computed, 1 reused" in r.stdout, (r.stdout, r.stderr[-2000:])
    assert (out / "notes.txt").read_text() == "mine"
    ids = {p["id"] for p in json.loads((out / "sweep.json").read_text())["points"]}
    assert {p.stem for p in (out / "points").iterdir()} == ids  # the point only the first sweep had is gone

    # a folder holding something else (an eval's output) is refused too, and kept
    ev = tmp_path / "ev"
    ev.mkdir()
    (ev / "report.json").write_text("{}")
    refused(cli_here("sweep", *first, "--out", ev), "holds an earlier run or other files")
    # a different number of runs is a different sweep (the points' results differ)
    refused(cli_here("sweep", "--set", "decision.pid_w.kp=0.008,0.005", "--runs", "4", "--out", out), "another sweep")


def test_a_damaged_sweep_json_is_said_as_damaged(tmp_path):
    """A sweep folder whose sweep.json is cut short was refused as holding "no sweep.json"."""
    out = tmp_path / "si"
    args = ["--set", "decision.pid_w.kp=0.003,0.008", "--runs", "1", "--camera", "analytic", "--out", out]
    assert cli_here("sweep", *args).returncode == 0
    (out / "sweep.json").write_text('{"sweep": ')
    before = snapshot(out)
    refused(cli_here("sweep", *args), f"--out {out}: {out / 'sweep.json'} is unreadable or corrupt")
    assert snapshot(out) == before
    r = cli_here("sweep", *args, "--force")  # replaced as the damaged sweep of vdock's that it is (its
    assert r.returncode == 0 and "2 points x 1 run" in r.stdout, r.stderr  # whole points are reused)
    assert json.loads((out / "sweep.json").read_text())["points"]


@pytest.mark.parametrize("sets, needle", [
    (["decision.pid_w.kp=abc"], "decision.pid_w.kp: expected a number, got 'abc'"),
    (["decision.pid_w.kq=1"], "decision.pid_w.kq: unknown key"),
    (["decision.pid_w.kp"], "expected KEY=VALUE"),
    (["decision.pid_w.kp="], "decision.pid_w.kp: an empty value"),
    (["decision.pid_w.kp=1,,2"], "decision.pid_w.kp: an empty value"),
    (["decision.pid_w.kp=1", "decision.pid_w.kp=2"], "decision.pid_w.kp: given twice"),
    (["decision.pid_w.kp=1,1.0"], "give the same config"),
    (["a..b=1"], "not a dotted config key"),
    (["failure.max_retries=-1"], "failure.max_retries: must be >= 0"),
    (["failure.max_retries=1,1000000000000"], "failure.max_retries: must be <= 100, got 1000000000000"),
    (["failure.max_retries=1e12"], "failure.max_retries: expected an integer"),
    (["failure.total_timeout_s=60,1e300"], "failure.total_timeout_s: must be <= 86400.0"),
    (["decision.pid_w.kp=.nan"], "decision.pid_w.kp: must be finite, got nan"),
    (["decision.pid_w.kp=0.005,.inf"], "decision.pid_w.kp: must be finite, got inf"),
    (["decision.pid_w.kp=1e200"], "decision.pid_w.kp: must be <= 10000.0"),
    (["tracker.max_missed=10000000000"], "tracker.max_missed: must be <= 1000"),
    (["decision.pid_w.kp=[1,2"], "is not a YAML value"),
    ([], "give at least one"),
])
def test_bad_sets_refused_in_one_line(sets, needle):
    with pytest.raises(VdockError) as exc:  # InputError, or the schema's ConfigError naming the key
        build_points(Config(), sets)
    assert needle in str(exc.value)


def test_bad_set_on_the_command_line(tmp_path):
    refused(cli("sweep", "--set", "decision.pid_w.kp=abc", "--out", tmp_path / "o"), "decision.pid_w.kp")  # a process
    refused(cli_here("sweep", "--zip", "--set", "decision.pid_w.kp=1,2", "--set", "failure.max_retries=1",
                "--out", tmp_path / "o"), "--zip: the --set lists differ in length")
    assert not (tmp_path / "o").exists()


def test_values_grid_and_zip():
    assert parse_set("camera.distortion=[0,0,0,0,0],[0.1,0,0,0,0]") == \
        ("camera.distortion", [[0, 0, 0, 0, 0], [0.1, 0, 0, 0, 0]])
    assert parse_set("detector.track_frames=3, 5") == ("detector.track_frames", [3, 5])
    keys, grid = build_points(Config(), ["decision.pid_w.kp=1,2", "failure.max_retries=0,1,2"])
    assert keys == ["decision.pid_w.kp", "failure.max_retries"] and len(grid) == 6
    assert grid[0].overrides == {"decision.pid_w.kp": 1.0, "failure.max_retries": 0}
    assert grid[5].cfg.decision.pid_w.kp == 2.0 and grid[5].cfg.failure.max_retries == 2
    _, pairs = build_points(Config(), ["decision.pid_w.kp=1,2", "failure.max_retries=0,1"], zip_lists=True)
    assert [p.overrides["failure.max_retries"] for p in pairs] == [0, 1] and len(pairs) == 2


def _rep(rate, lo, hd, lat, t):
    return {"success_rate": rate, "success_rate_ci95": [lo, 1.0], "heading_deg": {"p95": hd},
            "lateral_cm": {"p95": lat}, "time_s": {"median": t}}


def test_ranking_order():
    pts = [{"id": "a", "report": _rep(0.9, 0.8, 1.0, 0.1, 30)},
           {"id": "b", "report": _rep(1.0, 0.7, 2.0, 0.1, 30)},
           {"id": "c", "report": _rep(1.0, 0.9, 2.0, 0.1, 30)},
           {"id": "d", "report": _rep(1.0, 0.9, 1.0, 0.2, 30)},
           {"id": "e", "report": _rep(1.0, 0.9, 1.0, 0.1, 40)},
           {"id": "f", "report": _rep(1.0, 0.9, 1.0, 0.1, 35)},
           {"id": "g", "report": _rep(0.0, 0.0, None, None, None)}]
    assert [p["id"] for p in ranked(pts)] == ["f", "e", "d", "c", "b", "a", "g"]
    assert [p["rank"] for p in ranked(pts)] == list(range(1, 8))


def test_a_key_inside_another_refused():
    for sets in (["decision.pid_w.kp=0.003", "decision.pid_w={kp: 0.005}"],
                 ["decision.pid_w={kp: 0.005}", "decision.pid_w.kp=0.003"]):
        with pytest.raises(VdockError, match="one is inside the other"):
            build_points(Config(), sets)
    build_points(Config(), ["decision.pid_w.kp=1", "decision.pid_w.kd=1"])  # siblings are fine


def test_a_huge_grid_is_counted_first_and_refused_above_the_limit(tmp_path):
    big = ["--set", "decision.pid_w.kp=" + ",".join(str(k) for k in range(1, 41)),
           "--set", "decision.pid_w.kd=" + ",".join(str(k) for k in range(1, 41)),
           "--set", "failure.max_retries=" + ",".join(str(k) for k in range(40))]
    refused(cli_here("sweep", *big, "--out", tmp_path / "o"), "64000 points (40 x 40 x 40 values) is more than "
                                                           "--max-points 10000")
    said: list[int] = []
    _, pts = build_points(Config(), ["decision.pid_w.kp=1,2", "failure.max_retries=0,1,2"], announce=said.append)
    assert said == [6] and len(pts) == 6
    with pytest.raises(VdockError, match="6 points"):
        build_points(Config(), ["decision.pid_w.kp=1,2", "failure.max_retries=0,1,2"], max_points=5)
    r = cli("sweep", "--set", "decision.pid_w.kp=0.004", "--runs", "2", "--out", tmp_path / "one")
    assert r.returncode == 0, r.stderr[-2000:]
    assert "1 point x 2 runs: 1 computed" in r.stdout


def test_a_users_file_named_like_a_sweep_output_is_never_overwritten(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "results.csv").write_text("my own results\n")
    for extra in ([], ["--force"]):
        refused(cli_here("sweep", "--set", "decision.pid_w.kp=0.004", "--runs", "2", "--out", out, *extra),
                "results.csv in it is not from a sweep (no sweep.json)")
    assert (out / "results.csv").read_text() == "my own results\n" and sorted(os.listdir(out)) == ["results.csv"]


def test_a_point_missing_its_csv_is_recomputed(tmp_path):
    out = tmp_path / "sw"
    args = ["sweep", "--set", "decision.pid_w.kp=0.004,0.006", "--runs", "2", "--out", out]
    assert cli(*args).returncode == 0
    csv_file = sorted((out / "points").glob("*.csv"))[0]
    before = csv_file.read_text()
    csv_file.unlink()
    r = cli_here(*args)  # the rerun in-process
    assert r.returncode == 0 and "1 computed, 1 reused" in r.stdout, (r.stdout, r.stderr[-2000:])
    assert csv_file.read_text() == before


def test_retries_without_cluster_refused(tmp_path):
    for command in ("eval", "sweep"):
        extra = ["--set", "decision.pid_w.kp=0.004"] if command == "sweep" else []
        refused(cli_here(command, *extra, "--runs", "2", "--retries", "3", "--out", tmp_path / "o"),
                "--retries needs --cluster")


def test_a_key_only_images_read_needs_the_rendered_camera(tmp_path):
    """With the analytic camera every point would be the same evaluation: refused before any work."""
    for key in ("sim.real_light", "benchmark.colours.red", "detector"):
        with pytest.raises(VdockError, match=f"--set {key}: has no effect with the analytic camera"):
            check_keys_matter(["decision.pid_w.kp", key], "analytic")
        check_keys_matter([key], "rendered")
    check_keys_matter(["detectorx.a", "sim.real_lights"], "analytic")  # only those keys and their insides
    refused(cli_here("sweep", "--set", "detector.min_area_px=5,50", "--runs", "2", "--out", tmp_path / "o"),
            "--set detector.min_area_px: has no effect with the analytic camera")
    assert not (tmp_path / "o").exists()

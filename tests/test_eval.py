"""Monte-Carlo evaluation (issue: docking you can trust)."""

import json
import subprocess
import sys

from clitools import cli_here, fresh_python

from vdock.config import Config
from vdock.sim.evaluation import EvalSettings, errors_of, plan_run, report, run_many, wilson


def test_200_noisy_analytic_runs(cfg):
    """1 px feature noise and 5 % dropped frames: >= 99.5 % docked (at most 1 of 200 failed), tight final
    errors.  (200 runs, not 1000: on seed 0 all 1000 dock, and each 200-run slice of them has the 1000's
    p95s: lateral 0.050-0.059 cm, heading 1.33-1.44 deg; the 1000 runs took 85 s of CI's 10 minutes.)"""
    res = run_many(cfg, EvalSettings(feature_noise_px=1.0, drop_prob=0.05), 200, seed=0, jobs=2)
    r = report(res)
    assert r["runs"] == 200 and r["success_rate"] >= 0.995, r
    assert r["lateral_cm"]["p95"] <= 1.0 and r["heading_deg"]["p95"] <= 2.0, r


def test_kicks_and_drags_all_recover(cfg):
    s = EvalSettings(kick_prob=1.0, kick_max_deg=90.0, drag_prob=1.0, drag_max_cm=100.0)
    res = run_many(cfg, s, 150, seed=1, jobs=2)
    r = report(res)
    assert r["docked"] == 150, [(x.index, x.reason) for x in res if not x.docked]


def test_same_results_whatever_the_jobs(cfg):
    s = EvalSettings(feature_noise_px=1.0, drop_prob=0.05, kick_prob=0.5, drag_prob=0.5)
    a = run_many(cfg, s, 24, seed=5, jobs=1)
    b = run_many(cfg, s, 24, seed=5, jobs=2)
    assert [(r.docked, r.t_s, r.x_cm) for r in a] == [(r.docked, r.t_s, r.x_cm) for r in b]
    c = run_many(cfg, s, 4, seed=6, jobs=1)  # another seed: other starts (4 runs show it as well as 24)
    assert [r.start for r in a[:4]] != [r.start for r in c]


def test_a_run_that_raises_is_a_failed_run_not_the_end_of_the_eval(cfg):
    """An exception in a run (here a config the worker's schema check refuses) is that run's failure."""
    cfg.sim.dt_s = -1.0
    for jobs in (1, 2):
        res = run_many(cfg, EvalSettings(), 3, seed=0, jobs=jobs)
        assert [r.index for r in res] == [0, 1, 2] and not any(r.docked for r in res)
        assert {r.reason for r in res} == {"error: ConfigError: config sim.dt_s: must be >= 0.005, got -1.0"}
        assert errors_of(res) == res and res[0].start == plan_run(0, 0, EvalSettings())[0].start
        assert report(res)["failures"] == {res[0].reason: 3}


def test_wilson_interval():
    lo, hi = wilson(995, 1000)
    assert 0.988 < lo < 0.995 < hi < 0.999
    assert wilson(0, 0) == (0.0, 0.0)


def test_rendered_eval_docks(cfg):
    res = run_many(cfg, EvalSettings(camera="rendered", feature_noise_px=0.0, drop_prob=0.0), 4, seed=2, jobs=2)
    assert all(r.docked for r in res), [(r.index, r.reason) for r in res]


def test_cli_json_report_and_plots(tmp_path):
    r = subprocess.run([sys.executable, "-m", "vdock.cli", "eval", "--runs", "12", "--jobs", "2", "--seed", "3",
                        "--json", "--out", str(tmp_path)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert set(rep) >= {"runs", "docked", "success_rate", "lateral_cm", "heading_deg", "time_s", "failures"}
    assert set(rep["lateral_cm"]) == {"median", "p95", "max"} and set(rep["time_s"]) == {"median", "p95"}
    assert rep["runs"] == 12
    for p in ("eval_map.png", "eval_errors.png", "runs.csv", "report.json"):
        assert (tmp_path / p).exists()
    bad = cli_here("eval", "--runs", "0")  # in-process: refused before any work
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1


def test_the_outcome_map_shows_the_runs_that_raised(cfg, tmp_path):
    """Runs that raised (a worker's error, a plan that failed: no start) are a group of their own on the
    map, counted in the legend; every run is in one group."""
    from vdock.plots import eval_plots, outcome_groups
    from vdock.sim.evaluation import failed_run

    ok = run_many(cfg, EvalSettings(), 3, seed=1)
    bad = Config()
    bad.sim.dt_s = -1.0  # refused by the worker's schema check: each run raises
    raised = run_many(bad, EvalSettings(), 2, seed=1)
    unplanned = failed_run(5, 1, {"no_such_setting": 1}, "error: TypeError: unexpected")
    results = ok + raised + [unplanned]
    groups = outcome_groups(results)
    assert sum(len(runs) for _, _, runs in groups) == len(results)
    labels = [label for label, _, _ in groups]
    assert labels[0] == f"docked ({sum(r.docked for r in ok)})" and labels[-1] == "error (3, 1 with no start)", labels
    paths = eval_plots(results, cfg, tmp_path)
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in paths)
    other = outcome_groups([failed_run(0, 1, {}, "some_new_reason")])
    assert [label for label, _, _ in other] == ["other (1)"]


def test_a_rendered_eval_loads_the_kernels_before_its_workers_fork():
    """``--jobs N`` with a rendered camera renders and detects one frame in the parent first, so
    the forked workers inherit the compiled kernels: a fresh process has the detector's, the
    renderer's and the real light's loaded after it (with numba's cache cold, N workers would
    otherwise compile and save the same functions at once)."""
    code = (
        "from vdock.config import Config\n"
        "from vdock.sim import evaluation, light_kernels, raster\n"
        "from vdock.vision import kernels\n"
        "fs = (kernels._run_codes, kernels._judge_runs, raster.coverage, light_kernels.expose)\n"
        "before = [len(f.signatures) for f in fs]\n"
        "cfg = Config()\n"
        "cfg.sim.real_light = 1.0\n"
        "evaluation.load_kernels(cfg)\n"
        "print(before, [len(f.signatures) for f in fs])\n")
    r = fresh_python(code)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["[0,", "0,", "0,", "0]", "[1,", "1,", "1,", "1]"]


def test_a_rendered_eval_whose_first_frame_fails_reports_it_per_run(cfg, monkeypatch):
    """The parent's frame before the fork (load_kernels) failing does not end the eval with a
    traceback: each run meets the fault again and records it as its failure."""
    from vdock.sim import rendered_source

    def boom(self, *a, **k):
        raise RuntimeError("renderer fault")

    from vdock.sim import evaluation

    monkeypatch.setattr(rendered_source.RenderedSource, "features", boom)
    loads, load = [], evaluation.load_kernels
    monkeypatch.setattr(evaluation, "load_kernels", lambda c: loads.append(c) or load(c))
    res = run_many(cfg, EvalSettings(camera="rendered"), 2, seed=0, jobs=2)
    assert [r.reason for r in res] == ["error: RuntimeError: renderer fault"] * 2
    assert len(loads) == 1  # run_many loaded them in the parent, once

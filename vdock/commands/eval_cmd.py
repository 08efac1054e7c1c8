"""``vdock eval``: Monte-Carlo dockings from random starts, with disturbances."""

from __future__ import annotations

import sys
import time
from dataclasses import asdict

from vdock import config
from vdock.argtypes import integer, number
from vdock.errors import InputError
from vdock.fileio import add_force, check_run_dir, prepare_run_dir
from vdock.runlog import EVAL_FILES, json_text, write_json, write_rows


def add_parser(sub, add_config, triple) -> None:
    p = sub.add_parser("eval", help="success rate and errors over many random dockings")
    p.add_argument("--runs", type=integer(1, 1_000_000), default=200, help="number of dockings (default 200)")
    p.add_argument("--jobs", type=integer(1, 256), default=1, help="worker processes (default 1)")
    p.add_argument("--camera", choices=["analytic", "rendered"], default="analytic")
    from vdock.cli import add_light
    add_light(p)
    p.add_argument("--seed", type=integer(0, 2**32 - 1), default=0)
    p.add_argument("--out", default="runs/eval", metavar="DIR")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    p.add_argument("--noise-px", type=number(0, 100), default=None,
                   help="feature noise (default 1.0 px with the analytic camera, 0 with the rendered one)")
    p.add_argument("--drop", type=number(0, 1), default=None,
                   help="dropped-frame probability (default 0.05 analytic, 0 rendered)")
    p.add_argument("--latency", type=integer(0, 100), default=None, help="camera latency in cycles (default 0)")
    p.add_argument("--backlash-deg", type=number(0, 90), default=None, help="servo backlash (default 0)")
    p.add_argument("--servo-lag-s", type=number(0, 10), default=None, help="servo first-order lag (default 0)")
    p.add_argument("--slip", type=number(0, 1), default=None, help="wheel slip fraction, up to (default 0)")
    p.add_argument("--kicks", type=number(0, 1), default=None, help="share of runs with a heading kick (default 0)")
    p.add_argument("--kick-max-deg", type=number(0, 180), default=None, help="largest kick (default 90)")
    p.add_argument("--drags", type=number(0, 1), default=None, help="share of runs with a drag (default 0)")
    p.add_argument("--drag-max-cm", type=number(0, 1000), default=None, help="longest drag (default 100)")
    add_force(p)
    add_config(p)


_MAP = {"noise_px": "feature_noise_px", "drop": "drop_prob", "latency": "latency_cycles",
        "backlash_deg": "servo_backlash_deg", "servo_lag_s": "servo_lag_s", "slip": "slip", "kicks": "kick_prob",
        "kick_max_deg": "kick_max_deg", "drags": "drag_prob", "drag_max_cm": "drag_max_cm"}


def run(args) -> int:
    from vdock.sim.evaluation import EvalSettings, report, run_many

    cfg = config.load(args.config)
    if args.light is not None:
        if args.camera != "rendered":
            raise InputError("--light needs --camera rendered")
        cfg.sim.real_light = args.light
    s = EvalSettings(camera=args.camera)
    if args.camera == "rendered":
        # the rendered camera has its own noise and misses, and its own tracker: no feature-level extras
        s.feature_noise_px, s.drop_prob = 0.0, 0.0
    for a, k in _MAP.items():  # argparse has checked the ranges
        v = getattr(args, a)
        if v is not None:
            setattr(s, k, v)
    check_run_dir(args.out, "--out", args.force, EVAL_FILES, (args.config,))
    out = prepare_run_dir(args.out, "--out", EVAL_FILES)
    from tqdm import tqdm

    bar = lambda it: tqdm(it, total=args.runs, desc="dockings", unit="run", file=sys.stderr,  # noqa: E731
                          disable=None, leave=False)
    t0 = time.perf_counter()
    results = run_many(cfg, s, args.runs, args.seed, args.jobs, bar)
    wall = time.perf_counter() - t0
    rep = report(results)
    write_json(out / "report.json", {**rep, "seed": args.seed, "settings": asdict(s), "wall_s": round(wall, 2)})
    rows = [{"index": r.index, "x0_cm": r.start[0], "y0_cm": r.start[1], "heading0_deg": r.start[2],
             "docked": int(r.docked), "reason": r.reason or "", "t_s": r.t_s, "x_cm": r.x_cm,
             "heading_err_deg": r.heading_err_deg, "retries": r.retries} for r in results]
    write_rows(out / "runs.csv", rows, list(rows[0]))
    from vdock.plots import eval_plots

    plots = eval_plots(results, cfg, out)
    if args.json:
        print(json_text(rep))
    else:
        lo, hi = rep["success_rate_ci95"]
        print(f"{rep['docked']}/{rep['runs']} docked: {100 * rep['success_rate']:.2f} % "
              f"(95 % interval {100 * lo:.2f}-{100 * hi:.2f} %), {wall:.1f} s wall, {args.jobs} job(s)")
        for k, unit in (("time_s", "s"), ("lateral_cm", "cm"), ("heading_deg", "deg")):
            v = rep[k]
            print(f"  {k:12s} " + "  ".join(f"{n} {x:.3f} {unit}" for n, x in v.items() if x is not None))
        if rep["failures"]:
            print("  failures: " + ", ".join(f"{k} {v}" for k, v in sorted(rep["failures"].items())))
        print("wrote " + ", ".join(str(p) for p in [out / "report.json", out / "runs.csv", *plots]))
    return 0

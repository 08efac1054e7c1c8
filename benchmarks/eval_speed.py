"""Wall time of `vdock eval`-style Monte-Carlo runs: 1000 analytic dockings with 1 px
feature noise and 5 % dropped frames, with 2 jobs (target <= 60 s), and the same
work on 1 job as the in-process baseline.

    python3 benchmarks/eval_speed.py [--runs 1000]
"""

from __future__ import annotations

import argparse
import json
import time

from vdock.config import Config
from vdock.sim.evaluation import EvalSettings, report, run_many


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--no-baseline", action="store_true")
    a = ap.parse_args()
    cfg, s = Config(), EvalSettings(feature_noise_px=1.0, drop_prob=0.05)
    t0 = time.perf_counter()
    res = run_many(cfg, s, a.runs, seed=0, jobs=2)
    t2 = time.perf_counter() - t0
    print(f"{a.runs} analytic runs, 2 jobs: {t2:.1f} s wall ({1e3 * t2 / a.runs:.1f} ms/run); target <= 60 s")
    print("report:", json.dumps(report(res)))
    if not a.no_baseline:
        t0 = time.perf_counter()
        run_many(cfg, s, a.runs, seed=0, jobs=1)
        t1 = time.perf_counter() - t0
        print(f"same runs, 1 job: {t1:.1f} s; speed-up with 2 jobs {t1 / t2:.2f}x")


if __name__ == "__main__":
    main()

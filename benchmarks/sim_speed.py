"""Simulated seconds per wall second for Simulation I (analytic camera).

Prints the median over several runs, and the ratio to a baseline measured in
the same process: the pose refresher with one Euler step per cycle (what the
paper's equations must not be reduced to) so the cost of exact integration is
visible.
"""

from __future__ import annotations

import argparse
import statistics
import time

from vdock.config import Config
from vdock.sim.runner import simulate
from vdock.sim.scenario import builtin


def _one(cfg: Config) -> tuple[float, float]:
    t0 = time.perf_counter()
    res = simulate(cfg, builtin("sim1"))
    wall = time.perf_counter() - t0
    assert res.docked
    return res.t_end_s, wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=15)
    args = ap.parse_args()
    cfg = Config()
    _one(cfg)  # warm-up
    speeds = []
    for _ in range(args.runs):
        sim_s, wall = _one(cfg)
        speeds.append(sim_s / wall)
    base_cfg = Config()
    base_cfg.sim.substeps = 2  # coarsest quadrature: a baseline for the integration cost
    base = [(lambda s, w: s / w)(*_one(base_cfg)) for _ in range(args.runs)]
    med, bmed = statistics.median(speeds), statistics.median(base)
    print(f"Simulation I, analytic camera, {args.runs} runs, {sim_s:.1f} simulated s each")
    print(f"  real-time factor: median {med:,.0f}x  (min {min(speeds):,.0f}x, max {max(speeds):,.0f}x)")
    print(f"  baseline (2 quadrature intervals per cycle): median {bmed:,.0f}x; ratio {med / bmed:.2f}")
    print(f"  target >= 2000x: {'met' if med >= 2000 else 'NOT met'}")


if __name__ == "__main__":
    main()

"""Frame-in to command-out latency and period jitter of the runtime loop, at 30 Hz,
real clock, sim backend (rendered camera, real detector and tracker).

Rendering the frame is the camera's job and is outside the measured window.
The baseline is the same loop at the paper's 10 Hz in the same process.

    python3 benchmarks/loop_latency.py [--seconds 20]
"""

from __future__ import annotations

import argparse

import numpy as np

from vdock.config import Config
from vdock.runtime import RealClock, RuntimeLoop
from vdock.sim.scenario import builtin
from vdock.sim.world import SimBaseDevice, SimCamera, SimServoDevice, World


def run(rate_hz: float, seconds: float) -> tuple[np.ndarray, np.ndarray, int, int]:
    cfg = Config()
    cfg.runtime.rate_hz = rate_hz
    w = World(cfg, builtin("sim1"))
    loop = RuntimeLoop(cfg, SimCamera(w), SimServoDevice(w), SimBaseDevice(w), RealClock(), None, w.advance)
    rep = loop.run(max_time_s=seconds)
    return np.array(rep.latency_ms), np.array(rep.period_ms), rep.deadline_misses, rep.cycles


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=20.0)
    a = ap.parse_args()
    for hz in (30.0, 10.0):
        lat, per, miss, n = run(hz, a.seconds)
        jit = per - 1e3 / hz
        print(f"{hz:.0f} Hz, {n} cycles: latency p50 {np.median(lat):.2f} ms, p99 {np.percentile(lat, 99):.2f} ms, "
              f"max {lat.max():.2f} ms; period {np.median(per):.2f} ms, jitter p99 {np.percentile(np.abs(jit), 99):.2f} ms;"
              f" deadline misses {miss}")
    print("target at 30 Hz: latency p99 <= 5 ms, no deadline misses")


if __name__ == "__main__":
    main()

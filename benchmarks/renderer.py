"""Renderer speed: ms per 640x480 frame, today's renderer against the one it replaced, same run.

The old implementation (8x8 supersampled marker, real light as a dozen numpy
passes) is loaded from git at ``BASELINE`` (``git show``) as modules of their own,
so both are timed in one process on the same poses: random poses 40-350 cm out,
+-70 deg around the entrance, clutter 120, one thread.  Rows: the clean view
(``render_layers``), the simple nuisances of the ideal-light sim, and full real
light (severity 1, 3 px of motion blur, every nuisance drawn as a run draws it).

    python3 benchmarks/renderer.py [--frames 300] [--rounds 3] [--site 3]
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import statistics
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from vdock.config import Config
from vdock.sim.nuisance import Nuisance

BASELINE = "ad7820a"  # main before the fast renderer (issue 16)
ROOT = Path(__file__).resolve().parent.parent


def load_old(name: str):
    """``vdock.sim.<name>`` as it was at BASELINE, as a module ``old_<name>``."""
    src = subprocess.run(["git", "-C", str(ROOT), "show", f"{BASELINE}:vdock/sim/{name}.py"],
                         check=True, capture_output=True, text=True).stdout
    spec = importlib.util.spec_from_loader(f"old_{name}", loader=None)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    exec(compile(src, f"{BASELINE}:vdock/sim/{name}.py", "exec"), mod.__dict__)
    return mod


def poses(n: int, seed: int = 0) -> list[tuple[float, float, float]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        d, phi = rng.uniform(40, 350), math.radians(rng.uniform(-70, 70))
        x, y = d * math.sin(phi), -d * math.cos(phi)
        out.append((x, y, math.atan2(-y, -x) + math.radians(rng.uniform(-15, 15))))
    return out


def time_ms(fn, ps) -> list[float]:
    ts = []
    for p in ps:
        t0 = time.perf_counter()
        fn(p)
        ts.append((time.perf_counter() - t0) * 1e3)
    return ts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--site", type=int, default=3)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    old_light, old_renderer = load_old("real_light"), load_old("renderer")
    from vdock.sim.real_light import SiteCamera
    from vdock.sim.renderer import Renderer
    cfg = Config()
    cfg.sim.real_light = 1.0
    ps = poses(args.frames)
    nz = Nuisance.random(np.random.default_rng(2), 0.5)  # what a rendered ideal-light run uses
    impl = {}
    for tag, lmod, rmod in (("old", old_light, old_renderer), ("new", None, None)):
        site = (lmod.SiteCamera if lmod else SiteCamera).of(cfg, args.site)
        r = (rmod.Renderer if rmod else Renderer)(site.cfg, seed=args.site, clutter=120)
        impl[tag] = {
            "clean view": lambda p, r=r: r.render_layers(*p, 0.0),
            "ideal light, nuisances": lambda p, r=r: r.render(*p, 0.0, nz),
            "real light 1": lambda p, r=r, lt=site.light: r.render(*p, 0.0, light=lt, blur_px=3.0),
        }
    for tag in impl:  # warm-up: compilation, the noise bank
        for fn in impl[tag].values():
            for p in ps[:3]:
                fn(p)
    res: dict = {(t, k): [] for t in impl for k in impl[t]}
    for _ in range(args.rounds):
        for k in impl["new"]:
            for t in impl:
                res[(t, k)].append(statistics.median(time_ms(impl[t][k], ps)))
    print(f"renderer, 640x480, {args.frames} poses x {args.rounds} rounds, one thread, baseline {BASELINE}")
    for k in impl["new"]:
        o, n = statistics.median(res[("old", k)]), statistics.median(res[("new", k)])
        print(f"  {k:24s} old median {o:6.2f} ms   new median {n:6.2f} ms   {o / n:5.1f}x faster"
              f"   (round medians new {', '.join(f'{v:.2f}' for v in res[('new', k)])})")


if __name__ == "__main__":
    main()

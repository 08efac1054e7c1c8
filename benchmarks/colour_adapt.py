"""Does online colour adaptation (``detector.adapt``) help?  The vision pipeline with it on and
off on the same rendered sequences under real light.

Each sequence is one site (a print and a light, ``--light``, default 1) seen from a seeded pose
40-350 cm out, +-60 deg around the entrance, for ``--frames`` frames at 30 Hz while the servo
pans +-8 deg at 0.5 Hz (motion blur from the pan rate); the marker is hidden for 10 frames in
the middle (a person walking past), so that the search has to find it again.  Per frame: B
visible (truth from the camera model, the accuracy report's rule), found within 3 px of its
truth, or found elsewhere (wrong).  Prints both rates, on vs off, per seed.

    python3 benchmarks/colour_adapt.py [--sequences 40] [--frames 90] [--light 1] [--seeds 0,1]
"""

from __future__ import annotations

import argparse
import copy
import math

import numpy as np

from vdock.benchmark import Marker
from vdock.camera_model import VirtualCamera
from vdock.config import Config
from vdock.sim.accuracy import _visible
from vdock.sim.real_light import SiteCamera, detector_config
from vdock.sim.renderer import Renderer
from vdock.vision.pipeline import VisionPipeline
from vdock.vision.tracker import camera_rate


def sequence(cfg: Config, seed: int, frames: int, light: float):
    """(frame, truth, b_visible) of one seeded sequence."""
    rng = np.random.default_rng([seed, 31])
    site = SiteCamera.of(cfg, seed, light)
    r = Renderer(site.cfg, seed=seed, clutter=int(rng.integers(60, 200)))
    vc, marker = VirtualCamera(cfg), Marker.of(cfg.benchmark)
    d = rng.uniform(40, 350)
    phi = math.radians(rng.uniform(-60, 60))
    x, y = d * math.sin(phi), -d * math.cos(phi)
    h = math.atan2(-y, -x) + math.radians(rng.uniform(-6, 6))
    dt = 1.0 / 30.0
    hide = set(range(frames // 2 - 5, frames // 2 + 5))
    prev = None
    for k in range(frames):
        servo = 8.0 * math.sin(2 * math.pi * 0.5 * k * dt)
        rate = camera_rate(0.0, servo, servo if prev is None else prev, dt)
        prev = servo
        shown = k not in hide
        img = r.render(x, y, h, servo, marker=shown, light=site.light,
                       blur_px=site.blur_px(rate, cfg.camera.kx_px))
        truth = vc.observe(x, y, h, servo)
        vis = shown and _visible(cfg, marker, truth, x, y, h, "B")
        yield img, truth, vis, rate, dt


def run(cfg: Config, seeds: list[int], n: int, frames: int, light: float) -> None:
    on = copy.deepcopy(cfg)
    on.detector.adapt = True
    print(f"{n} sequences x {frames} frames per seed, real light {light}; B found (within 3 px) "
          "and wrong, per visible frame / per frame")
    for sd in seeds:
        tot = {"off": [0, 0, 0, 0], "on": [0, 0, 0, 0]}  # visible, found, wrong, frames
        adapted = 0
        for i in range(n):
            pipes = {"off": VisionPipeline(detector_config(cfg, light)), "on": VisionPipeline(detector_config(on, light))}
            for img, truth, vis, rate, dt in sequence(cfg, sd * 1000 + i, frames, light):
                for name, p in pipes.items():
                    _, det = p.process(img, dt, rate)
                    f = det.features
                    t = tot[name]
                    t[3] += 1
                    ok = f.B_f and vis and abs(f.u_B - truth.u_B) <= 3.0
                    t[0] += int(vis)
                    t[1] += int(ok)
                    t[2] += int(f.B_f and not ok)
            adapted += int(pipes["on"].adapter.updates > 0)
        for name, (v, f, w, fr) in tot.items():
            print(f"  seed {sd} adapt {name:3s}: B found {100 * f / max(v, 1):6.2f} % of {v} visible frames, "
                  f"wrong {100 * w / fr:5.2f} % of {fr} frames")
        print(f"  seed {sd}: the adapter was taught in {adapted} of {n} sequences")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sequences", type=int, default=40)
    ap.add_argument("--frames", type=int, default=90)
    ap.add_argument("--light", type=float, default=1.0)
    ap.add_argument("--seeds", default="0,1")
    a = ap.parse_args()
    run(Config(), [int(s) for s in a.seeds.split(",")], a.sequences, a.frames, a.light)


if __name__ == "__main__":
    main()

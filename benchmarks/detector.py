"""Detector speed on 640x480 rendered frames with noise and clutter, one core.

Prints ms per frame (median, p95) for the full frame and for the tracked search
window, and, on the same frames with an AprilTag pasted in, pupil-apriltags
(tag36h11, quad_decimate 2) and cv2.aruco as baselines with the ratios.  Then
tracking on rendered sequences (the camera panning at 15 deg/s, 30 Hz): the
refinement from the previous frame's segments that the pipeline runs between
searches.  The frames have real light (``--light``, default 1: a faded print under
a partly balanced warm lamp, shade, glare, blur, noise, JPEG; 0: ideal colours).
Then the accuracy report of 300 seeded views per seed, ideal colours and real
light, and the real-light effects one group at a time (seed 0).

    python3 benchmarks/detector.py [--frames 200] [--light 1] [--seeds 0,1,2,3,4,5] [--no-accuracy]
"""

from __future__ import annotations

import argparse
import json
import math
import time

import cv2
import numpy as np

from vdock.config import Config
from vdock.sim.nuisance import Nuisance
from vdock.sim.real_light import SiteCamera, detector_config
from vdock.sim.renderer import Renderer
from vdock.vision.detector import MarkerDetector


LIGHT = 1.0  # set from --light


def _views(cfg: Config, n: int, seed: int, heading_deg: float, length: int) -> list[list[np.ndarray]]:
    """``n`` seeded starts 40-350 cm out, +-70 deg around the entrance, each rendered ``length``
    times with the servo panning 0.5 deg per frame (15 deg/s at 30 Hz), centred on 0.  With real
    light, every 20 starts are a new site (print and light); a sequence's blur is the pan's."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        if i % 20 == 0:
            site = SiteCamera.of(cfg, seed * 1000 + i, LIGHT)
            r = Renderer(site.cfg, seed=seed + i, clutter=180)
        d = rng.uniform(40, 350)
        phi = math.radians(rng.uniform(-70, 70))
        x, y = d * math.sin(phi), -d * math.cos(phi)
        h = math.atan2(-y, -x) + math.radians(rng.uniform(-heading_deg, heading_deg))
        nz = Nuisance(gain=rng.uniform(0.7, 1.2), noise_sigma=rng.uniform(1, 4), seed=int(rng.integers(1 << 30)))
        blur = None if length == 1 else site.blur_px(math.radians(15.0), cfg.camera.kx_px)
        out.append([r.render(x, y, h, 0.5 * (k - (length - 1) / 2), nz, light=site.light, blur_px=blur)
                    for k in range(length)])
    return out


def frames(cfg: Config, n: int, seed: int = 0) -> list[np.ndarray]:
    """``n`` single views."""
    return [v[0] for v in _views(cfg, n, seed, 15.0, 1)]


def sequences(cfg: Config, n: int, length: int = 10, seed: int = 2) -> list[list[np.ndarray]]:
    """``n`` panning sequences of ``length`` frames."""
    return _views(cfg, n, seed, 10.0, length)


def accuracy(cfg: Config, seeds: list[int]) -> None:
    """The accuracy report per seed, ideal colours and full real light; the effects one at a time."""
    from vdock.sim.accuracy import evaluate, recall_by_size
    from vdock.sim.real_light import EFFECTS

    keys = ("B_rate", "L_rate", "R_rate", "u_B_err_median_px", "u_B_err_p95_px", "dl_rel_err_median", "swaps",
            "false_B_rate")
    print("accuracy, 300 seeded views per seed (targets: B 0.98, L/R 0.95, u_B 0.2/0.6 px, dl 0.01, 0 swaps, "
          "false B 0.01)")
    print("  light  seed   " + "  ".join(f"{k:>17s}" for k in keys))
    real = []
    for light in (0.0, 1.0):
        for sd in seeds:
            sc = evaluate(cfg, 300, sd, light=light)
            r = sc.report()
            print(f"  {light:4.1f}  {sd:4d}   " + "  ".join(f"{r[k]:17.4g}" for k in keys))
            if light > 0:
                real.append(sc)
    print("  real light, B found / visible by apparent size (the border line's length down, the wider panel across):")
    print(recall_by_size(real))
    print("  real light one group of effects at a time, seed 0:")
    for eff in sorted(EFFECTS):
        r = evaluate(cfg, 300, 0, light=1.0, effects=frozenset([eff])).report()
        print(f"  {eff:>10s}   " + "  ".join(f"{r[k]:17.4g}" for k in keys))


def paste_tag(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    side = int(rng.integers(60, 140))
    tag = cv2.aruco.generateImageMarker(d, int(rng.integers(0, 500)), side)
    tag = cv2.copyMakeBorder(tag, side // 8, side // 8, side // 8, side // 8, cv2.BORDER_CONSTANT, value=255)
    out = img.copy()
    H, W = out.shape[:2]
    y, x = int(rng.integers(0, H - tag.shape[0])), int(rng.integers(0, W - tag.shape[1]))
    out[y:y + tag.shape[0], x:x + tag.shape[1]] = cv2.cvtColor(tag, cv2.COLOR_GRAY2BGR)
    return out


_KEEP: list = []


def in_rounds(methods: dict, items: list, rounds: int) -> dict:
    """ms per call of each method: each method over all items in turn, ``rounds`` times over,
    so that a slow spell of this (shared) machine hits all of them alike."""
    out: dict = {k: [] for k in methods}
    for _ in range(rounds):
        for name, (fn, arg_of) in methods.items():
            for it in items:
                arg = arg_of(it)
                if arg is None:
                    continue
                t0 = time.perf_counter()
                fn(arg)
                out[name].append((time.perf_counter() - t0) * 1e3)
    return {k: np.array(v) for k, v in out.items()}


def tracking_times(cfg: Config, det: MarkerDetector, n_seq: int) -> tuple[np.ndarray, int, int]:
    """ms per frame of the refinement from the previous frame's segments, on panning sequences."""
    from vdock.vision.pipeline import VisionPipeline
    pipe = VisionPipeline(cfg)
    ts, held, tried = [], 0, 0
    for seq in sequences(cfg, n_seq):
        prev = det.detect(seq[0])
        for img in seq[1:]:
            if not prev.features.B_f:
                break
            pipe.last = prev
            shift = pipe._shift_px(math.radians(15.0), 1 / 30)
            t0 = time.perf_counter()
            cur = det.track(img, prev, shift)
            ts.append((time.perf_counter() - t0) * 1e3)
            tried += 1
            if cur is None:
                break
            held += 1
            prev = cur
    return np.array(ts), held, tried


def pipeline_times(cfg: Config, n_seq: int) -> np.ndarray:
    """ms per frame of the vision pipeline (tracking, window search every track_frames + 1
    frames, full frame when lost) on the panning sequences, their first frames left out."""
    from vdock.vision.pipeline import VisionPipeline
    ts = []
    for seq in sequences(cfg, n_seq):
        pipe = VisionPipeline(cfg)
        pipe.detect(seq[0], 1 / 30, math.radians(15.0))
        for img in seq[1:]:
            t0 = time.perf_counter()
            pipe.detect(img, 1 / 30, math.radians(15.0))
            ts.append((time.perf_counter() - t0) * 1e3)
    return np.array(ts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=3, help="passes of every method over the frames")
    ap.add_argument("--light", type=float, default=1.0, help="real-light severity of the timed frames, 0-1")
    ap.add_argument("--seeds", default="0,1,2,3,4,5", help="accuracy seeds")
    ap.add_argument("--no-accuracy", action="store_true")
    args = ap.parse_args()
    global LIGHT
    LIGHT = args.light
    cv2.setNumThreads(1)
    cfg = detector_config(Config(), LIGHT)  # the simulated camera's response (sim/real_light)
    det = MarkerDetector(cfg)
    rng = np.random.default_rng(1)
    imgs = [paste_tag(f, rng) for f in frames(cfg, args.frames)]
    grays = [cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in imgs]
    dets = [det.detect(f) for f in imgs]
    items = []
    for i, d in enumerate(dets):
        win = None
        if d.bbox is not None:
            x0, y0, x1, y1 = d.bbox
            m = cfg.detector.track_margin_px + 0.5 * (y1 - y0)
            win = (int(x0 - m), int(y0 - m), int(x1 + m), int(y1 + m))
        items.append((i, win))
    methods = {
        "vdock full frame": (det.detect, lambda it: imgs[it[0]]),
        "vdock tracked window": (lambda p: det.detect(*p), lambda it: None if it[1] is None else (imgs[it[0]], it[1])),
    }
    try:
        from pupil_apriltags import Detector
        at = Detector(families="tag36h11", nthreads=1, quad_decimate=2.0)
        _KEEP.append(at)  # its teardown can corrupt the heap: never collected, os._exit below
        methods["pupil-apriltags (36h11, decimate 2)"] = (at.detect, lambda it: grays[it[0]])
    except ImportError:
        print("  pupil-apriltags not installed (pip install 'vdock[bench]'): baseline skipped")
    ar = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11),
                                 cv2.aruco.DetectorParameters())
    methods["cv2.aruco (36h11)"] = (ar.detectMarkers, lambda it: imgs[it[0]])
    for fn, arg in methods.values():  # warm-up
        for it in items[:10]:
            if arg(it) is not None:
                fn(arg(it))
    t = in_rounds(methods, items, args.rounds)
    tr, held, tried = tracking_times(cfg, det, max(10, args.frames // 10))
    t["vdock tracking"] = tr
    t["vdock pipeline, per tracked frame"] = pipeline_times(cfg, max(10, args.frames // 10))
    print(f"{len(imgs)} frames 640x480, clutter, real light {args.light:g}, 1 thread, {args.rounds} rounds "
          f"(B found in {sum(d.features.B_f for d in dets)})")
    full = np.median(t["vdock full frame"])
    for name, v in t.items():
        line = f"  {name:36s} median {np.median(v):6.2f} ms   p95 {np.percentile(v, 95):6.2f} ms"
        if not name.startswith("vdock"):
            line += f"   vdock full frame {np.median(v) / full:.1f}x faster"
        if name == "vdock tracking":
            line += f"   ({held} of {tried} frames held from the previous frame's segments)"
        print(line)
    print("  targets: full <= 1.5 ms median and <= 3 ms p95, tracked window <= 0.5 ms median")
    if not args.no_accuracy:
        accuracy(cfg, [int(x) for x in args.seeds.split(",")])


if __name__ == "__main__":
    import os
    import sys

    main()
    sys.stdout.flush()
    os._exit(0)  # pupil-apriltags 1.0.4 can corrupt the heap at interpreter teardown

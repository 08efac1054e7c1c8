"""Detector speed on 640x480 rendered frames with noise and clutter, one core.

Prints ms per frame (median, p95) for the full frame and for the tracked search
window, and, on the same frames with an AprilTag pasted in, pupil-apriltags
(tag36h11, quad_decimate 2) and cv2.aruco as baselines with the ratios.
Also prints the accuracy report of the 300 seeded views.

    python3 benchmarks/detector.py [--frames 200] [--no-accuracy]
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
from vdock.sim.renderer import Renderer
from vdock.vision.detector import MarkerDetector


def frames(cfg: Config, n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    r = Renderer(cfg, seed=seed, clutter=180)
    out = []
    for _ in range(n):
        d = rng.uniform(40, 350)
        phi = math.radians(rng.uniform(-70, 70))
        x, y = d * math.sin(phi), -d * math.cos(phi)
        h = math.atan2(-y, -x) + math.radians(rng.uniform(-15, 15))
        nz = Nuisance(gain=rng.uniform(0.7, 1.2), noise_sigma=rng.uniform(1, 4), seed=int(rng.integers(1 << 30)))
        out.append(r.render(x, y, h, 0.0, nz))
    return out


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


def timed(fn, items) -> np.ndarray:
    ts = []
    for it in items:
        t0 = time.perf_counter()
        fn(it)
        ts.append((time.perf_counter() - t0) * 1e3)
    return np.array(ts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--no-accuracy", action="store_true")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    cfg = Config()
    det = MarkerDetector(cfg)
    rng = np.random.default_rng(1)
    imgs = [paste_tag(f, rng) for f in frames(cfg, args.frames)]
    for f in imgs[:10]:
        det.detect(f)  # warm-up
    full = timed(det.detect, imgs)
    dets = [det.detect(f) for f in imgs]
    wins = []
    for d in dets:
        if d.bbox is not None:
            x0, y0, x1, y1 = d.bbox
            m = cfg.detector.track_margin_px + 0.5 * (y1 - y0)
            wins.append((int(x0 - m), int(y0 - m), int(x1 + m), int(y1 + m)))
        else:
            wins.append(None)
    pairs = [(f, w) for f, w in zip(imgs, wins) if w is not None]
    tracked = timed(lambda p: det.detect(p[0], p[1]), pairs)
    print(f"{len(imgs)} frames 640x480, noise and clutter, 1 thread (B found in {sum(d.features.B_f for d in dets)})")
    print(f"  vdock full frame     median {np.median(full):6.2f} ms   p95 {np.percentile(full, 95):6.2f} ms")
    print(f"  vdock tracked window median {np.median(tracked):6.2f} ms   p95 {np.percentile(tracked, 95):6.2f} ms")
    base = {}
    try:
        from pupil_apriltags import Detector
        at = Detector(families="tag36h11", nthreads=1, quad_decimate=2.0)
        grays = [cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in imgs]
        at.detect(grays[0])
        base["pupil-apriltags (tag36h11, decimate 2)"] = timed(at.detect, grays)
    except ImportError:
        print("  pupil-apriltags not installed (pip install pupil-apriltags): baseline skipped")
    ar = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11),
                                 cv2.aruco.DetectorParameters())
    base["cv2.aruco (36h11)"] = timed(ar.detectMarkers, imgs)
    for name, t in base.items():
        print(f"  {name:38s} median {np.median(t):6.2f} ms   p95 {np.percentile(t, 95):6.2f} ms   "
              f"vdock full frame is {np.median(t) / np.median(full):.1f}x faster")
    print("  targets: full <= 1.5 ms median and <= 3 ms p95, tracked <= 0.5 ms median")
    if not args.no_accuracy:
        from vdock.vision.evaluate import evaluate
        print("accuracy, 300 seeded views:", json.dumps({k: (round(v, 4) if isinstance(v, float) else v)
                                                        for k, v in evaluate(cfg, 300, 0).report().items()}))


if __name__ == "__main__":
    import os
    import sys

    main()
    sys.stdout.flush()
    os._exit(0)  # pupil-apriltags 1.0.4 can corrupt the heap at interpreter teardown

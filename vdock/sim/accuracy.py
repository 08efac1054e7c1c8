"""Score the detector against the camera model's ground truth on seeded rendered views.

The views cover distances 30-380 cm, all three areas, random aim offsets and
nuisances, plus empty scenes (no marker) for the false-detection rate.  Used
by the accuracy test and by ``benchmarks/detector.py``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterator, Optional

import numpy as np

from vdock.benchmark import Marker
from vdock.config import Config
from vdock.features import Features
from vdock.sim.nuisance import Nuisance
from vdock.sim.real_light import EFFECTS, Light, PrintLook, detector_config, palette_config
from vdock.sim.renderer import Renderer
from vdock.camera_model import VirtualCamera


@dataclass
class View:
    image: np.ndarray
    truth: Features
    pose: tuple[float, float, float]  # x_cm, y_cm, heading_rad
    area: str
    empty: bool
    b_visible: bool  # B and its whole border line in the frame, dl >= 8 px
    l_visible: bool  # L seen, its panel more than 6 deg from edge-on
    r_visible: bool
    nuisance: Nuisance = field(default_factory=Nuisance)


def _visible(cfg: Config, marker: Marker, truth: Features, x: float, y: float, h: float, name: str) -> bool:
    cam = cfg.camera
    p = truth.vertices.get(name)
    if p is None:
        return False
    margin = 4.0
    if not (margin <= p.u <= cam.width_px - 1 - margin and margin <= p.v <= cam.height_px - 1 - margin):
        return False
    if name == "B":
        return truth.dl is not None and truth.dl >= 8.0 and p.v + truth.dl <= cam.height_px - 1 - margin
    panel = marker.left if name == "L" else marker.right
    vx, vy, _ = marker.vertex(name)
    return panel.view_angle_deg(x, y, vx, vy) > 6.0


def sample_views(cfg: Config, n: int, seed: int = 0, empty_fraction: float = 0.15, nuisance: float = 1.0,
                 scenes: int = 8, light: float = 0.0, effects: frozenset = EFFECTS) -> Iterator[View]:
    """``n`` seeded views; about ``empty_fraction`` of them without the marker.

    ``light`` > 0: each scene is a site with its own print and light (:mod:`vdock.sim.real_light`)
    at that severity, which replace the simple nuisances; the poses are the same as with 0."""
    rng = np.random.default_rng(seed)
    lrng = np.random.default_rng([seed, 11])
    looks = [PrintLook.of(cfg.benchmark.colours, lrng, light, effects) for _ in range(scenes + 2)]
    pcfg = [palette_config(cfg, lk) if light > 0 else cfg for lk in looks]
    renderers = [Renderer(pcfg[k], seed=int(rng.integers(1 << 30)), clutter=int(rng.integers(60, 220)))
                 for k in range(scenes)]
    # the hard case: a wall of the marker's green (and one blue) right behind it
    from vdock.sim.renderer import panorama
    g, b = cfg.benchmark.colours.green, cfg.benchmark.colours.blue
    renderers.append(Renderer(pcfg[-2], background=panorama(cfg, 7, 80, wall_bgr=(int(g[2]), int(g[1]), int(g[0])))))
    renderers.append(Renderer(pcfg[-1], background=panorama(cfg, 8, 80, wall_bgr=(int(b[2]), int(b[1]), int(b[0])))))
    lights = [Light.of(np.random.default_rng([seed, 12, k]), light, lk.gloss, effects) for k, lk in enumerate(looks)]
    vc = VirtualCamera(cfg)
    marker = Marker.of(cfg.benchmark)
    for i in range(n):
        k = i % len(renderers)
        r = renderers[k]
        empty = rng.random() < empty_fraction
        area = ("S1", "S2", "S3")[i % 3]
        d = rng.uniform(30, 380)
        if area == "S3":
            phi = rng.uniform(-44, 44)
        elif area == "S1":
            phi = rng.uniform(46, 130)
        else:
            phi = -rng.uniform(46, 130)
        # phi: bearing of the robot seen from B, from the entrance normal (-y), positive to the right (+x)
        x, y = d * math.sin(math.radians(phi)), -d * math.cos(math.radians(phi))
        to_b = math.atan2(-y, -x)
        h = to_b + math.radians(rng.uniform(-18, 18))
        nz = Nuisance.random(rng, nuisance)
        img = r.render(x, y, h, 0.0, nz, marker=not empty, light=lights[k] if light > 0 else None)
        truth = Features.none() if empty else vc.observe(x, y, h, 0.0)
        yield View(img, truth, (x, y, h), marker.area(x, y), empty,
                   not empty and _visible(cfg, marker, truth, x, y, h, "B"),
                   not empty and _visible(cfg, marker, truth, x, y, h, "L"),
                   not empty and _visible(cfg, marker, truth, x, y, h, "R"), nz)


@dataclass
class Score:
    views: int = 0
    b_visible: int = 0
    b_found: int = 0
    l_visible: int = 0
    l_found: int = 0
    r_visible: int = 0
    r_found: int = 0
    empty: int = 0
    false_b: int = 0
    swaps: int = 0
    u_b_err: list = field(default_factory=list)
    u_lr_err: list = field(default_factory=list)
    dl_rel_err: list = field(default_factory=list)
    misses: list = field(default_factory=list)  # (index, what) for inspection
    b_sizes: list = field(default_factory=list)  # (dl px, widest panel px, found) of each visible B

    def add(self, i: int, v: View, f: Features) -> None:
        self.views += 1
        if v.empty:
            self.empty += 1
            self.false_b += int(f.B_f)
            return
        t = v.truth
        if v.b_visible:
            self.b_visible += 1
            widths = [abs(p.u - t.u_B) for p in (t.vertices.get("L"), t.vertices.get("R")) if p is not None]
            self.b_sizes.append((float(t.dl), max(widths, default=0.0), bool(f.B_f)))
            if f.B_f:
                self.b_found += 1
                self.u_b_err.append(abs(f.u_B - t.u_B))
                self.dl_rel_err.append(abs(f.dl - t.dl) / t.dl)
            else:
                self.misses.append((i, "B"))
        for name, vis in (("L", v.l_visible), ("R", v.r_visible)):
            got = getattr(f, f"u_{name}")
            if vis:
                setattr(self, f"{name.lower()}_visible", getattr(self, f"{name.lower()}_visible") + 1)
                if got is not None:
                    setattr(self, f"{name.lower()}_found", getattr(self, f"{name.lower()}_found") + 1)
                    self.u_lr_err.append(abs(got - getattr(t, f"u_{name}")))
                else:
                    self.misses.append((i, name))
        # a swap: a reported L (R) that sits where the truth has the other vertex
        for name, other in (("L", "R"), ("R", "L")):
            got, tv, to = getattr(f, f"u_{name}"), getattr(t, f"u_{name}"), getattr(t, f"u_{other}")
            if got is not None and to is not None and (tv is None or abs(got - to) < abs(got - tv)):
                self.swaps += 1

    def report(self) -> dict:
        def q(a: list, p: float) -> Optional[float]:
            return float(np.percentile(a, p)) if a else None

        rate = lambda a, b: a / b if b else None  # noqa: E731
        return {
            "views": self.views, "empty": self.empty,
            "B_rate": rate(self.b_found, self.b_visible), "B_visible": self.b_visible,
            "L_rate": rate(self.l_found, self.l_visible), "L_visible": self.l_visible,
            "R_rate": rate(self.r_found, self.r_visible), "R_visible": self.r_visible,
            "u_B_err_median_px": q(self.u_b_err, 50), "u_B_err_p95_px": q(self.u_b_err, 95),
            "u_LR_err_median_px": q(self.u_lr_err, 50),
            "dl_rel_err_median": q(self.dl_rel_err, 50), "dl_rel_err_p95": q(self.dl_rel_err, 95),
            "swaps": self.swaps, "false_B_rate": rate(self.false_b, self.empty),
        }


def evaluate(cfg: Config, n: int = 300, seed: int = 0, detector=None, light: float = 0.0,
             effects: frozenset = EFFECTS) -> Score:
    """The detector's score on ``n`` seeded views (``light``: real-light severity, 0 = ideal colours)."""
    from vdock.vision.detector import MarkerDetector

    det = detector or MarkerDetector(detector_config(cfg, light))
    sc = Score()
    for i, v in enumerate(sample_views(cfg, n, seed, light=light, effects=effects)):
        sc.add(i, v, det.detect(v.image).features)
    return sc


DL_BINS_PX = (8.0, 12.0, 16.0, 24.0, 48.0)
PANEL_BINS_PX = (0.0, 3.0, 6.0, 12.0, 24.0)


def recall_by_size(scores: list[Score]) -> str:
    """B found / visible by the marker's apparent size: the border line's length (dl) down the
    rows, the wider panel's width (B to L or R) across, over ``scores`` together. Where the misses
    lie says what kind they are: far views, or a panel seen nearly edge-on, or neither."""
    def label(bins: tuple, k: int) -> str:
        return f"{bins[k]:g}-{bins[k + 1]:g}" if k + 1 < len(bins) else f">={bins[k]:g}"

    def index(bins: tuple, x: float) -> int:
        return max(k for k in range(len(bins)) if x >= bins[k])

    cells: dict = {}
    for sc in scores:
        for dl, wide, found in sc.b_sizes:
            c = cells.setdefault((index(DL_BINS_PX, dl), index(PANEL_BINS_PX, wide)), [0, 0])
            c[0] += found
            c[1] += 1
    head = "  dl px \\ panel px " + "".join(f"{label(PANEL_BINS_PX, j):>12s}" for j in range(len(PANEL_BINS_PX)))
    lines = [head]
    for i in range(len(DL_BINS_PX)):
        row = []
        for j in range(len(PANEL_BINS_PX)):
            found, seen = cells.get((i, j), (0, 0))
            row.append(f"{f'{found}/{seen}' if seen else '-':>12s}")
        lines.append(f"  {label(DL_BINS_PX, i):>18s} " + "".join(row))
    return "\n".join(lines)

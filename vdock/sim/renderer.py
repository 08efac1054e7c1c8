"""Draws the camera's view of the V marker so the real detector runs in closed loop.

- Geometry: the camera model of eq. (2)-(5) (:mod:`vdock.geometry`) plus the
  config's lens distortion; each band edge is subdivided so distorted edges bend.
- Hidden faces: a panel shows its printed face only from in front of it
  (benchmark.md), its grey back otherwise; panels are painted far to near.
- Anti-aliasing: each pixel gets the exact area of every polygon in its square
  (:mod:`vdock.sim.raster`); pixel centres follow OpenCV ((0, 0) is the centre
  of the top-left pixel, which spans -0.5..0.5).  A far panel's polygons are cut
  by the near panel's outline first, so abutting polygons share a pixel in
  proportion to their areas.
- Background: a seeded 360-degree panorama (wall, floor, clutter with marker
  colours among it) that turns with the camera.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import cv2
import numpy as np

from vdock.benchmark import Marker, Panel
from vdock.config import Config
from vdock.geometry import CameraPose
from vdock.alloc import keep_freed_memory
from vdock.sim.lens import project_camera_points
from vdock.sim.nuisance import Nuisance
from vdock.sim.raster import composite, coverage
from vdock.sim.real_light import Light

_NEAR_CM = 1.0
_EDGE_SUBDIV = 6


def _bgr(rgb: list[float]) -> tuple[float, float, float]:
    return (float(rgb[2]), float(rgb[1]), float(rgb[0]))


def _clip_near(pc: np.ndarray, near: float) -> np.ndarray:
    """Sutherland-Hodgman clip of a camera-frame polygon against z >= near."""
    out = []
    n = len(pc)
    for i in range(n):
        a, b = pc[i], pc[(i + 1) % n]
        ina, inb = a[2] >= near, b[2] >= near
        if ina:
            out.append(a)
        if ina != inb:
            t = (near - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    return np.array(out) if out else np.zeros((0, 3))


@dataclass
class Quad:
    """A panel rectangle s in [s0, s1] along the panel, z in [z0, z1]; a colour (BGR)."""

    panel: Panel
    s0: float
    s1: float
    z0: float
    z1: float
    bgr: tuple[float, float, float]

    def outline(self) -> np.ndarray:
        """Ground-frame (x, y, z) outline, edges subdivided, counter-clockwise in (s, z)."""
        k = _EDGE_SUBDIV
        ss = np.linspace(self.s0, self.s1, k + 1)
        zs = np.linspace(self.z0, self.z1, k + 1)
        s = np.concatenate([ss[:-1], np.full(k, self.s1), ss[::-1][:-1], np.full(k, self.s0)])
        z = np.concatenate([np.full(k, self.z0), zs[:-1], np.full(k, self.z1), zs[::-1][:-1]])
        p = self.panel
        return np.stack([p.spine[0] + s * p.direction[0], p.spine[1] + s * p.direction[1], z], axis=1)


@dataclass
class Side:
    """One side of a panel as the renderer draws it: its quads' outlines one after another."""

    quads: list[Quad]
    points: np.ndarray = field(init=False)  # ground frame (N x 3)
    starts: np.ndarray = field(init=False)  # quad k is points[starts[k]:starts[k + 1]]

    def __post_init__(self) -> None:
        outlines = [q.outline() for q in self.quads]
        self.points = np.concatenate(outlines)
        self.starts = np.cumsum([0] + [len(o) for o in outlines])


def panorama(cfg: Config, seed: int, clutter: int = 60, distractors: bool = True,
             wall_bgr: Optional[tuple[int, int, int]] = None) -> np.ndarray:
    """A seeded 360-degree background strip (H x round(2 pi kx) x 3, BGR)."""
    cam = cfg.camera
    rng = np.random.default_rng(seed)
    h, w = cam.height_px, int(round(2 * math.pi * cam.kx_px))
    img = np.empty((h, w, 3), np.uint8)
    wall = np.array(wall_bgr if wall_bgr is not None else rng.integers(70, 200, 3), np.float32)
    floor = np.array(rng.integers(40, 140, 3), np.float32)
    horizon = int(cam.v0_px + rng.uniform(5, 40))
    ramp = np.linspace(0.85, 1.1, h, dtype=np.float32)[:, None]
    img[:horizon] = np.clip(wall[None, None, :] * ramp[:horizon, :, None], 0, 255).astype(np.uint8)
    img[horizon:] = np.clip(floor[None, None, :] * ramp[horizon:, :, None], 0, 255).astype(np.uint8)
    mc = cfg.benchmark.colours
    marker_cols = [_bgr(mc.red), _bgr(mc.green), _bgr(mc.blue), _bgr(mc.yellow), _bgr(mc.black), _bgr(mc.white)]
    for _ in range(clutter):
        if distractors and rng.random() < 0.35:
            col = tuple(float(np.clip(c * rng.uniform(0.8, 1.1), 0, 255)) for c in marker_cols[rng.integers(0, 6)])
        else:
            col = tuple(float(c) for c in rng.integers(0, 256, 3))
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        kind = rng.integers(0, 4)
        if kind == 0:
            sx, sy = int(rng.integers(5, 120)), int(rng.integers(5, 120))
            cv2.rectangle(img, (x, y), (x + sx, y + sy), col, -1, cv2.LINE_AA)
        elif kind == 1:
            cv2.circle(img, (x, y), int(rng.integers(3, 50)), col, -1, cv2.LINE_AA)
        elif kind == 2:
            cv2.line(img, (x, y), (x + int(rng.integers(-150, 150)), y + int(rng.integers(-150, 150))), col,
                     int(rng.integers(1, 8)), cv2.LINE_AA)
        else:
            pts = np.array([[x + int(rng.integers(-60, 60)), y + int(rng.integers(-60, 60))] for _ in range(3)],
                           np.int32)
            cv2.fillPoly(img, [pts], col, cv2.LINE_AA)
    return img


_warm = False  # the raster kernels are loaded in this process


class Renderer:
    """Renders frames of the marker from a robot pose.  One instance per scene (seed)."""

    def __init__(self, cfg: Config, seed: int = 0, background: Optional[np.ndarray] = None,
                 clutter: int = 60):
        keep_freed_memory()  # a frame a call: no page faults for each new one
        self.cfg = cfg
        self.cam = cfg.camera
        self.marker = Marker.of(cfg.benchmark)
        self.background = background if background is not None else panorama(cfg, seed, clutter)
        b, c = cfg.benchmark, cfg.benchmark.colours
        z_col0, z_col1 = b.height_cm - b.border_cm, b.height_cm
        z_top, z_bot = b.height_cm + b.top_band_cm, z_col0 - b.bottom_band_cm
        self._z = (z_bot, z_top)
        self._front: dict[str, Side] = {}
        self._back: dict[str, Side] = {}
        inner = {"left": _bgr(c.red), "right": _bgr(c.blue)}
        outer = {"left": _bgr(c.green), "right": _bgr(c.yellow)}
        for p in (self.marker.left, self.marker.right):
            L, sv = p.length_cm, p.vertex_offset_cm
            self._front[p.name] = Side([
                Quad(p, 0, L, z_col1, z_top, _bgr(c.black)),
                Quad(p, 0, sv, z_col0, z_col1, inner[p.name]),
                Quad(p, sv, L, z_col0, z_col1, outer[p.name]),
                Quad(p, 0, L, z_bot, z_col0, _bgr(c.white)),
            ])
            self._back[p.name] = Side([Quad(p, 0, L, z_bot, z_top, _bgr(c.back))])
        global _warm
        if not _warm:
            # load the raster kernels now, by drawing the marker once, not when it first comes into
            # view mid-run: a Ctrl-C that lands while llvmlite loads them from the cache (inside
            # its C callback) killed `vdock sim` with SIGSEGV once, under the test suite's load
            _warm = True
            self._layers(0.0, -100.0, math.pi / 2, 0.0, True)

    # ------------------------------------------------------------------ geometry
    def _to_camera(self, pose: CameraPose, pts: np.ndarray) -> np.ndarray:
        c, s = math.cos(pose.bearing_rad), math.sin(pose.bearing_rad)
        dx, dy = pts[:, 0] - pose.x_cm, pts[:, 1] - pose.y_cm
        return np.stack([dx * s - dy * c, pose.z_cm - pts[:, 2], dx * c + dy * s], axis=1)

    def _polygons(self, pose: CameraPose) -> tuple[list[list[tuple[np.ndarray, tuple[float, float, float]]]], bool]:
        """Projected (distorted) polygons of the visible panel sides, one list per panel, far to near;
        and whether one can hide the other: only with a back in view (the camera in front of both
        faces is inside the V's wedge, which is convex, so no line of sight crosses a panel)."""
        cam = self.cam
        panels = []
        backs = False
        for p in (self.marker.left, self.marker.right):
            mid = p.point(p.length_cm / 2)
            dist = math.hypot(mid[0] - pose.x_cm, mid[1] - pose.y_cm)
            face = p.face_seen_from(pose.x_cm, pose.y_cm)
            backs = backs or not face
            panels.append((dist, self._front[p.name] if face else self._back[p.name]))
        panels.sort(key=lambda t: -t[0])
        out = []
        for _, side in panels:
            polys = []
            pc = self._to_camera(pose, side.points)
            if pc[:, 2].min() >= _NEAR_CM:  # all in front of the camera: project once, split
                uv = project_camera_points(pc, cam.kx_px, cam.ky_px, cam.u0_px, cam.v0_px, cam.distortion)
                for k, q in enumerate(side.quads):
                    polys.append((uv[side.starts[k]:side.starts[k + 1]], q.bgr))
            else:
                for k, q in enumerate(side.quads):
                    qc = _clip_near(pc[side.starts[k]:side.starts[k + 1]], _NEAR_CM)
                    if len(qc) >= 3:
                        polys.append((project_camera_points(qc, cam.kx_px, cam.ky_px, cam.u0_px, cam.v0_px,
                                                            cam.distortion), q.bgr))
            if polys:
                out.append(polys)
        return out, backs and len(out) > 1

    # ------------------------------------------------------------------ drawing
    def render_clean(self, x_cm: float, y_cm: float, heading_rad: float, servo_deg: float,
                     marker: bool = True) -> np.ndarray:
        """The noiseless view: background plus anti-aliased marker (uint8 BGR)."""
        return self.render_layers(x_cm, y_cm, heading_rad, servo_deg, marker)[0]

    def render_layers(self, x_cm: float, y_cm: float, heading_rad: float, servo_deg: float,
                      marker: bool = True) -> tuple[np.ndarray, Optional[np.ndarray]]:
        """The noiseless view and the marker's coverage (H x W float32 0..1, None when not drawn)."""
        img, a, (x0, y0) = self._layers(x_cm, y_cm, heading_rad, servo_deg, marker)
        if a is None:
            return img, None
        alpha = np.zeros(img.shape[:2], np.float32)
        alpha[y0:y0 + a.shape[0], x0:x0 + a.shape[1]] = a
        return img, alpha

    def _layers(self, x_cm: float, y_cm: float, heading_rad: float, servo_deg: float,
                marker: bool) -> tuple[np.ndarray, Optional[np.ndarray], tuple[int, int]]:
        """The noiseless view, the marker's coverage in its box (None when not drawn) and the box's corner."""
        cam = self.cam
        pose = CameraPose.of(x_cm, y_cm, heading_rad, servo_deg, cam.height_cm)
        img = self._background_view(pose.bearing_rad)
        panels, hides = self._polygons(pose) if marker else ([], False)
        if not panels:
            return img, None, (0, 0)
        polys = [pc for panel in panels for pc in panel]
        allpts = np.concatenate([p for p, _ in polys])
        x0 = max(0, int(math.floor(allpts[:, 0].min())) - 1)
        y0 = max(0, int(math.floor(allpts[:, 1].min())) - 1)
        x1 = min(cam.width_px, int(math.ceil(allpts[:, 0].max())) + 2)
        y1 = min(cam.height_px, int(math.ceil(allpts[:, 1].max())) + 2)
        if x1 <= x0 or y1 <= y0:
            return img, None, (0, 0)
        # box coordinates: pixel u spans u - 0.5 .. u + 0.5, i.e. x0 + i spans i .. i + 1
        pts = allpts - np.array([x0 - 0.5, y0 - 0.5])
        starts = np.cumsum([0] + [len(p) for p, _ in polys]).astype(np.int64)
        colours = np.array([bgr for _, bgr in polys], np.float64)
        far = np.array([hides and k < len(panels[0]) for k in range(len(polys))])
        hull = np.zeros((0, 2))
        if hides:  # the near panel's outline (its hull: exact without lens distortion) hides the far one
            near = pts[starts[len(panels[0])]:]
            hull = near[cv2.convexHull(near.astype(np.float32), returnPoints=False)[:, 0]]
        cov = coverage(pts, starts, colours, far, np.ascontiguousarray(hull), y1 - y0, x1 - x0)
        return img, composite(img, cov, x0, y0), (x0, y0)

    def _background_view(self, bearing_rad: float) -> np.ndarray:
        bg = self.background
        W, w = bg.shape[1], self.cam.width_px
        # columns left-to-right look from bearing + half FOV to bearing - half FOV
        start = int(round((-bearing_rad * self.cam.kx_px) - self.cam.u0_px)) % W
        if start + w <= W:
            return bg[:, start:start + w].copy()
        # the strip's seam; a wide lens (w > 2 pi k_x, a field of view over 145 deg) sees it round more than once
        return bg[:, (start + np.arange(w)) % W]

    def render(self, x_cm: float, y_cm: float, heading_rad: float, servo_deg: float,
               nuisance: Optional[Nuisance] = None, marker: bool = True, light: Optional[Light] = None,
               blur_px: Optional[float] = None) -> np.ndarray:
        """A camera frame: the clean view, then either the real-light camera model (``light``,
        with ``blur_px`` of motion blur, None = drawn at random) or the simple ``nuisance``."""
        if light is not None and light.severity > 0:
            img, alpha, corner = self._layers(x_cm, y_cm, heading_rad, servo_deg, marker)
            return light.apply(img, alpha, blur_px, alpha_at=corner)
        img = self._layers(x_cm, y_cm, heading_rad, servo_deg, marker)[0]
        return nuisance.apply(img) if nuisance is not None else img

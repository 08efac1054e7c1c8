"""The V marker of shared/design/benchmark.md as geometry: panels, faces, areas.

Pure functions of the :class:`BenchmarkConfig`; used by the virtual camera,
the renderer and the marker printer so that all three agree.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from vdock.config import BenchmarkConfig


@dataclass(frozen=True)
class Panel:
    """One flat vertical panel: from the spine B outwards along ``direction``."""

    name: str  # "left" or "right"
    spine: tuple[float, float]
    direction: tuple[float, float]  # unit vector along the panel, in the ground plane
    normal: tuple[float, float]  # unit normal of the printed face, pointing to the approach zone
    length_cm: float
    vertex_offset_cm: float  # distance of L (or R) from the spine along the panel

    def point(self, s_cm: float) -> tuple[float, float]:
        return (self.spine[0] + s_cm * self.direction[0], self.spine[1] + s_cm * self.direction[1])

    def face_seen_from(self, x_cm: float, y_cm: float) -> bool:
        """A face is seen only from in front of its plane."""
        return (x_cm - self.spine[0]) * self.normal[0] + (y_cm - self.spine[1]) * self.normal[1] > 0.0

    def view_angle_deg(self, x_cm: float, y_cm: float, px: float, py: float) -> float:
        """Angle between the line of sight to (px, py) and the panel plane (0 = edge-on)."""
        dx, dy = x_cm - px, y_cm - py
        n = math.hypot(dx, dy)
        if n == 0:
            return 0.0
        return math.degrees(math.asin(max(-1.0, min(1.0, (dx * self.normal[0] + dy * self.normal[1]) / n))))


def _panel(name: str, b: tuple[float, float], v: tuple[float, float], length: float) -> Panel:
    dx, dy = v[0] - b[0], v[1] - b[1]
    n = math.hypot(dx, dy)
    d = (dx / n, dy / n)
    normal = (d[1], -d[0]) if name == "left" else (-d[1], d[0])
    # Printed faces look at the approach zone (y_g < 0).
    if normal[1] > 0:
        normal = (-normal[0], -normal[1])
    return Panel(name, b, d, normal, length, n)


@dataclass(frozen=True)
class Marker:
    cfg: BenchmarkConfig
    left: Panel
    right: Panel

    @staticmethod
    def of(cfg: BenchmarkConfig) -> "Marker":
        b = (cfg.vertex_b_cm[0], cfg.vertex_b_cm[1])
        return Marker(cfg, _panel("left", b, tuple(cfg.vertex_l_cm), cfg.panel_length_cm),
                      _panel("right", b, tuple(cfg.vertex_r_cm), cfg.panel_length_cm))

    @property
    def h_f(self) -> float:
        return self.cfg.height_cm

    def vertex(self, name: str) -> tuple[float, float, float]:
        """Ground (x, y, z) of the junction point of vertex ``name`` (L, B, R)."""
        xy = {"L": self.cfg.vertex_l_cm, "B": self.cfg.vertex_b_cm, "R": self.cfg.vertex_r_cm}[name]
        return (xy[0], xy[1], self.cfg.height_cm)

    def faces_seen(self, x_cm: float, y_cm: float) -> tuple[bool, bool]:
        return self.left.face_seen_from(x_cm, y_cm), self.right.face_seen_from(x_cm, y_cm)

    def area(self, x_cm: float, y_cm: float) -> str:
        """S1 (right of the wedge: L hidden), S2 (left: R hidden), S3 (both), or 'behind'."""
        left, right = self.faces_seen(x_cm, y_cm)
        if left and right:
            return "S3"
        if right:
            return "S1"
        if left:
            return "S2"
        return "behind"

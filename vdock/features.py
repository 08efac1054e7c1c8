"""The features vision hands to control each cycle (benchmark.md, 'Features').

A vertex that is not seen is ``None``; eq. (1)'s substitutions (u_R = 0,
u_L = image width) are applied by control, not here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional


@dataclass
class Vertex:
    u: float
    v: float


@dataclass
class Features:
    B_f: bool = False
    u_L: Optional[float] = None
    u_B: Optional[float] = None
    u_R: Optional[float] = None
    dl: Optional[float] = None
    vertices: dict = field(default_factory=dict)  # name -> Vertex or None (junction points, px)

    @staticmethod
    def none() -> "Features":
        return Features(False, None, None, None, None, {"L": None, "B": None, "R": None})

    def as_dict(self) -> dict:
        verts = {}
        for k in ("L", "B", "R"):
            p = self.vertices.get(k)
            verts[k] = None if p is None else {"u": round(p.u, 3), "v": round(p.v, 3)}
        r = lambda x: None if x is None else round(float(x), 3)  # noqa: E731
        return {"B_f": bool(self.B_f), "u_L": r(self.u_L), "u_B": r(self.u_B), "u_R": r(self.u_R),
                "dl": r(self.dl), "vertices": verts}

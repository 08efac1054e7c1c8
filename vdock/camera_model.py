"""The paper's image-infor virtual machine: eq. (2)-(7) plus the face rule.

Given the robot pose and the servo angle it returns the ideal features: each
vertex is seen when its panel face is seen from the camera (benchmark.md) and
it passes the field-of-view test of eq. (6); dl is eq. (7), k_y * l_B / z_c.
"""

from __future__ import annotations

from vdock.benchmark import Marker
from vdock.config import Config
from vdock.features import Features, Vertex
from vdock.geometry import CameraPose, in_image, project_ground_point


class VirtualCamera:
    def __init__(self, cfg: Config):
        self.cam = cfg.camera
        self.marker = Marker.of(cfg.benchmark)
        self._verts = {k: self.marker.vertex(k) for k in ("L", "B", "R")}

    def observe(self, x_cm: float, y_cm: float, heading_rad: float, servo_deg: float) -> Features:
        cam = self.cam
        pose = CameraPose.of(x_cm, y_cm, heading_rad, servo_deg, cam.height_cm)
        left, right = self.marker.faces_seen(x_cm, y_cm)
        seen_face = {"L": left, "R": right, "B": left or right}
        verts: dict = {}
        u: dict = {}
        zb = None
        for name, (px, py, pz) in self._verts.items():
            verts[name] = None
            u[name] = None
            if not seen_face[name]:
                continue
            uu, vv, zc = project_ground_point(pose, px, py, pz, cam.kx_px, cam.ky_px, cam.u0_px, cam.v0_px)
            if zc > 0 and in_image(uu, vv, cam.width_px, cam.height_px):
                verts[name] = Vertex(uu, vv)
                u[name] = uu
                if name == "B":
                    zb = zc
        if zb is None:
            f = Features.none()
            return f
        dl = cam.ky_px * self.marker.cfg.border_cm / zb
        return Features(True, u["L"], u["B"], u["R"], dl, verts)

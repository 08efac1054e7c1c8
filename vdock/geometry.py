"""Frames and the camera model of the paper, eq. (2)-(7).

Ground frame {G}: x_g along the entrance, y_g along its normal into the
station, z up; pose (x_g, y_g, eps_g) with eps_g counter-clockwise from X_g.
World frame {W}: origin at B, X_w = X_g, Y_w down, Z_w = Y_g, so a ground
point (x, y, z) is (x, h_f - z, y) in {W}.  The servo angle eps_s > 0 turns
the camera to the robot's left.

Two forms are kept on purpose: :func:`camera_from_world` is eq. (2)-(4)
written out with 4x4 matrices (the reading pinned by the tests), and
:func:`project_ground_point` is the same map in closed form, used in the hot
loop because it is ~50x faster than building matrices per point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def rot_y(theta: float) -> np.ndarray:
    """Rotation about Y by ``theta`` (rad), right-handed."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def ground_to_world(x_cm: float, y_cm: float, z_cm: float, h_f_cm: float) -> np.ndarray:
    """A ground point (x_g, y_g, z) in {W}: (x_g, h_f - z, y_g)."""
    return np.array([x_cm, h_f_cm - z_cm, y_cm])


def world_T_robot(x_cm: float, y_cm: float, heading_rad: float, h_f_cm: float) -> np.ndarray:
    """Eq. (2): ^wT_R = [Rot(Y, pi/2 - eps_g) | (x_g, h_v, y_g)]."""
    T = np.eye(4)
    T[:3, :3] = rot_y(math.pi / 2 - heading_rad)
    T[:3, 3] = [x_cm, h_f_cm, y_cm]
    return T


def robot_T_camera(servo_deg: float, h_c_cm: float) -> np.ndarray:
    """Eq. (3): ^RT_C = [Rot(Y, -eps_s) | (0, -h_c, 0)]."""
    T = np.eye(4)
    T[:3, :3] = rot_y(-math.radians(servo_deg))
    T[:3, 3] = [0.0, -h_c_cm, 0.0]
    return T


def camera_from_world(x_cm: float, y_cm: float, heading_rad: float, servo_deg: float,
                      h_c_cm: float, h_f_cm: float) -> np.ndarray:
    """Eq. (4): ^CT_W = (^wT_R ^RT_C)^-1."""
    return np.linalg.inv(world_T_robot(x_cm, y_cm, heading_rad, h_f_cm) @ robot_T_camera(servo_deg, h_c_cm))


@dataclass(frozen=True)
class CameraPose:
    """Camera centre and optical-axis bearing in {G}; cheap to build per cycle."""

    x_cm: float
    y_cm: float
    z_cm: float  # camera height above the ground (h_c)
    bearing_rad: float  # eps_g + eps_s: direction of the optical axis in the ground plane

    @staticmethod
    def of(x_cm: float, y_cm: float, heading_rad: float, servo_deg: float, h_c_cm: float) -> "CameraPose":
        return CameraPose(x_cm, y_cm, h_c_cm, heading_rad + math.radians(servo_deg))

    def to_camera(self, px: float, py: float, pz: float) -> tuple[float, float, float]:
        """Ground point -> camera frame (x right, y down, z forward), cm."""
        c, s = math.cos(self.bearing_rad), math.sin(self.bearing_rad)
        dx, dy = px - self.x_cm, py - self.y_cm
        return dx * s - dy * c, self.z_cm - pz, dx * c + dy * s


def project_ground_point(pose: CameraPose, px: float, py: float, pz: float, kx: float, ky: float,
                         u0: float, v0: float) -> tuple[float, float, float]:
    """Eq. (5) for one ground point: (u, v, z_c).  u, v are NaN when z_c <= 0."""
    xc, yc, zc = pose.to_camera(px, py, pz)
    if zc <= 1e-9:
        return math.nan, math.nan, zc
    return u0 + kx * xc / zc, v0 + ky * yc / zc, zc


def in_image(u: float, v: float, width: float, height: float) -> bool:
    """Eq. (6), pixel part: 0 <= u <= W and 0 <= v <= H."""
    return 0.0 <= u <= width and 0.0 <= v <= height


def wrap_deg(a: float) -> float:
    """Angle to (-180, 180]."""
    a = math.fmod(a + 180.0, 360.0)
    if a <= 0:
        a += 360.0
    return a - 180.0


def distort_normalized(x: np.ndarray, y: np.ndarray, dist: list[float]) -> tuple[np.ndarray, np.ndarray]:
    """Apply OpenCV's distortion model to normalised image coordinates."""
    k1, k2, p1, p2, k3 = (list(dist) + [0.0] * 5)[:5]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return xd, yd

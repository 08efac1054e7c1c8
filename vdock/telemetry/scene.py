"""The simulated dock as a Foxglove 3D scene (``foxglove.SceneUpdate``, metres, frame ``dock``
= the ground frame {G}): the robot at its true pose, the camera ray, the V marker, the
R_g circle and the entrance."""

from __future__ import annotations

import math

from foxglove import messages as fm

from vdock.config import Config

FRAME = "dock"
_ROBOT_M = (0.20, 0.15, 0.08)  # a box for the child robot (length, width, height)


def _c(r: float, g: float, b: float, a: float = 1.0):
    return fm.Color(r=r, g=g, b=b, a=a)


def _yaw(rad: float):
    return fm.Quaternion(x=0.0, y=0.0, z=math.sin(rad / 2), w=math.cos(rad / 2))


def _line(points_m: list, colour, thickness: float = 0.01, loop: bool = False):
    kind = fm.LinePrimitiveLineType.LineLoop if loop else fm.LinePrimitiveLineType.LineStrip
    return fm.LinePrimitive(type=kind, pose=fm.Pose(position=fm.Vector3(), orientation=_yaw(0.0)), thickness=thickness,
                            points=[fm.Point3(x=x, y=y, z=z) for x, y, z in points_m], color=colour)


def _entity(stamp, name: str, **prims):
    return fm.SceneEntity(timestamp=stamp, frame_id=FRAME, id=name, frame_locked=True, **prims)


def scene_update(cfg: Config, stamp, x_cm: float, y_cm: float, heading_rad: float, servo_deg: float,
                 sees_b: bool) -> bytes:
    """One cycle's scene; the static parts are sent each time so a late viewer has them."""
    bm, cm = cfg.benchmark, 0.01
    bx, by = bm.vertex_b_cm
    z_top, z_bot = bm.height_cm * cm, (bm.height_cm - bm.border_cm) * cm
    v = [(bm.vertex_l_cm[0] * cm, bm.vertex_l_cm[1] * cm), (bx * cm, by * cm), (bm.vertex_r_cm[0] * cm, bm.vertex_r_cm[1] * cm)]
    marker = [_line([(px, py, z) for px, py in v], _c(0.9, 0.1, 0.1), 0.006) for z in (z_top, z_bot)]
    marker += [_line([(px, py, z_bot), (px, py, z_top)], _c(0.1, 0.3, 1.0), 0.006) for px, py in v]
    rg = cfg.decision.r_g_cm * cm
    circle = [(bx * cm + rg * math.cos(a), by * cm + rg * math.sin(a), 0.0)
              for a in (2 * math.pi * k / 96 for k in range(96))]
    half = cfg.sim.entrance_half_width_cm * cm
    park = cfg.sim.park_line_y_cm * cm
    x, y = x_cm * cm, y_cm * cm
    cam_z = cfg.camera.height_cm * cm
    bearing = heading_rad + math.radians(servo_deg)
    reach = max(0.3, math.hypot(bx * cm - x, by * cm - y) + 0.1)
    ray = [(x, y, cam_z), (x + reach * math.cos(bearing), y + reach * math.sin(bearing), cam_z)]
    robot = fm.CubePrimitive(pose=fm.Pose(position=fm.Vector3(x=x, y=y, z=_ROBOT_M[2] / 2), orientation=_yaw(heading_rad)),
                             size=fm.Vector3(x=_ROBOT_M[0], y=_ROBOT_M[1], z=_ROBOT_M[2]), color=_c(0.2, 0.6, 0.9, 0.8))
    heading = fm.ArrowPrimitive(pose=fm.Pose(position=fm.Vector3(x=x, y=y, z=_ROBOT_M[2]), orientation=_yaw(heading_rad)),
                                shaft_length=0.12, shaft_diameter=0.012, head_length=0.04, head_diameter=0.03,
                                color=_c(1, 1, 1))
    ents = [
        _entity(stamp, "marker", lines=marker),
        _entity(stamp, "r_g", lines=[_line(circle, _c(0.2, 0.8, 0.2, 0.8), 0.005, loop=True)]),
        _entity(stamp, "entrance", lines=[_line([(bx * cm - half, park, 0.0), (bx * cm + half, park, 0.0)],
                                                _c(1, 0.6, 0), 0.01)]),
        _entity(stamp, "robot", cubes=[robot], arrows=[heading]),
        _entity(stamp, "camera_ray", lines=[_line(ray, _c(1, 1, 0) if sees_b else _c(0.5, 0.5, 0.5, 0.6), 0.004)]),
    ]
    return fm.SceneUpdate(entities=ents).encode()

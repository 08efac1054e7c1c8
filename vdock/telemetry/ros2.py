"""ROS 2 message definitions and their CDR encoding (``mcap-ros2-support``, no ROS needed):
``sensor_msgs/msg/Image``, ``sensor_msgs/msg/CameraInfo``, ``geometry_msgs/msg/Twist``."""

from __future__ import annotations

from functools import lru_cache
from typing import Callable

import numpy as np
from mcap_ros2._dynamic import serialize_dynamic

IMAGE, CAMERA_INFO, TWIST = "sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo", "geometry_msgs/msg/Twist"

_SEP = "=" * 80 + "\n"
_HEADER = (_SEP + "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
           + _SEP + "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n")
MSGDEFS = {
    IMAGE: ("std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\n"
            "uint32 step\nuint8[] data\n" + _HEADER),
    CAMERA_INFO: ("std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\n"
                  "float64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\n"
                  "sensor_msgs/RegionOfInterest roi\n" + _HEADER + _SEP
                  + "MSG: sensor_msgs/RegionOfInterest\nuint32 x_offset\nuint32 y_offset\nuint32 height\n"
                    "uint32 width\nbool do_rectify\n"),
    TWIST: "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n" + _SEP
           + "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n",
}


@lru_cache(maxsize=None)
def _encoder(name: str) -> Callable[[dict], bytes]:
    return serialize_dynamic(name, MSGDEFS[name])[name]


def _header(stamp_ns: int, frame_id: str) -> dict:
    return {"stamp": {"sec": stamp_ns // 1_000_000_000, "nanosec": stamp_ns % 1_000_000_000}, "frame_id": frame_id}


def image(stamp_ns: int, frame_id: str, img: np.ndarray) -> bytes:
    h, w = img.shape[:2]
    return _encoder(IMAGE)({"header": _header(stamp_ns, frame_id), "height": h, "width": w, "encoding": "bgr8",
                            "is_bigendian": 0, "step": w * 3, "data": np.ascontiguousarray(img).tobytes()})


def camera_info(stamp_ns: int, frame_id: str, w: int, h: int, D: list, K: list, R: list, P: list) -> bytes:
    roi = {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False}
    return _encoder(CAMERA_INFO)({"header": _header(stamp_ns, frame_id), "height": h, "width": w,
                                  "distortion_model": "plumb_bob", "d": D, "k": K, "r": R, "p": P,
                                  "binning_x": 0, "binning_y": 0, "roi": roi})


def twist(v_m_s: float, w_rad_s: float) -> bytes:
    return _encoder(TWIST)({"linear": {"x": float(v_m_s), "y": 0.0, "z": 0.0},
                            "angular": {"x": 0.0, "y": 0.0, "z": float(w_rad_s)}})

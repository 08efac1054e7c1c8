"""A cycle as Foxglove messages: which channels, which schemas, and the bytes.

Foxglove's well-known schemas (protobuf, encoded by the Foxglove SDK) where one
fits: the frame as ``foxglove.RawImage`` (lossless, so replay sees the very
pixels), ``foxglove.CameraCalibration``, the detection as
``foxglove.ImageAnnotations``, faults and transitions as ``foxglove.Log``, the
simulated dock as ``foxglove.SceneUpdate``; JSON with a JSON schema for the
rest.  With ``ros2`` the camera is ``sensor_msgs/msg/Image`` and
``sensor_msgs/msg/CameraInfo`` and the body command also goes out as
``geometry_msgs/msg/Twist`` (CDR, for ``ros2 bag``).

Every message of a cycle carries the same log time, t0 + the cycle's t_s.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
from foxglove import messages as fm

from vdock.config import Config
from vdock.telemetry import ros2 as r2
from vdock.telemetry.cycle import Cycle
from vdock.telemetry.scene import scene_update

FRAME_ID = "camera"


@dataclass(frozen=True)
class ChannelSpec:
    topic: str
    schema_name: str
    schema_encoding: str  # "protobuf", "jsonschema", "ros2msg"
    schema_data: bytes
    message_encoding: str  # "protobuf", "json", "cdr"


def _fox(topic: str, cls) -> ChannelSpec:
    s = cls.get_schema()
    return ChannelSpec(topic, s.name, s.encoding, bytes(s.data), "protobuf")


_NUM = {"type": ["number", "null"]}
_BOOL = {"type": ["boolean", "null"]}
_STR = {"type": ["string", "null"]}
_INT = {"type": "integer"}
_FEATS = {"type": ["object", "null"], "properties": {"B_f": _BOOL, "u_L": _NUM, "u_B": _NUM, "u_R": _NUM, "dl": _NUM}}


def _json(topic: str, name: str, title: str, **props) -> ChannelSpec:
    schema = {"title": name, "description": title, "type": "object", "properties": {"cycle": _INT, **props}}
    return ChannelSpec(topic, name, "jsonschema", json.dumps(schema).encode(), "json")


IMAGE = _fox("/camera/image", fm.RawImage)
CALIBRATION = _fox("/camera/calibration", fm.CameraCalibration)
ANNOTATIONS = _fox("/vision/annotations", fm.ImageAnnotations)
LOG = _fox("/vdock/log", fm.Log)
SCENE = _fox("/sim/scene", fm.SceneUpdate)
FEATURES = _json("/vision/features", "vdock.Features", "raw (detector) and tracked (what control saw) features, px",
                 raw=_FEATS, tracked=_FEATS, kind=_STR, l_set_px=_NUM, cam_rate_rad_s=_NUM)
STATE = _json("/control/state", "vdock.State", "the state machine: state, C1-C5, failure reason",
              state=_STR, c1=_BOOL, c2=_BOOL, c3=_BOOL, c4=_BOOL, c5=_BOOL, side_metric_px=_NUM, fault=_STR,
              reason=_STR, detail=_STR)
COMMANDS = _json("/control/commands", "vdock.Commands", "what was sent: body speed and servo angle",
                 v_cm_s=_NUM, w_rad_s=_NUM, servo_deg=_NUM)
SERVO = _json("/robot/servo", "vdock.Servo", "the pan servo: angle read back and commanded",
              angle_deg=_NUM, cmd_deg=_NUM)
BASE = _json("/robot/base", "vdock.Base", "base feedback and the contact signal control was given",
             v_cm_s=_NUM, w_rad_s=_NUM, contact=_BOOL, estop=_BOOL, fault=_STR)
LOOP = _json("/vdock/loop", "vdock.Loop", "the cycle: time step, camera turn rate, frame-in to command-out latency",
             t_s=_NUM, dt_s=_NUM, processed=_BOOL, reset=_BOOL, cam_rate_rad_s=_NUM, latency_ms=_NUM,
             deadline_miss=_BOOL)
TRUTH = _json("/sim/truth", "vdock.TruePose", "the simulated robot's true pose (ground frame)",
              x_cm=_NUM, y_cm=_NUM, heading_deg=_NUM)
ROS2_IMAGE = ChannelSpec(IMAGE.topic, r2.IMAGE, "ros2msg", r2.MSGDEFS[r2.IMAGE].encode(), "cdr")
ROS2_CALIBRATION = ChannelSpec(CALIBRATION.topic, r2.CAMERA_INFO, "ros2msg", r2.MSGDEFS[r2.CAMERA_INFO].encode(), "cdr")
ROS2_TWIST = ChannelSpec("/cmd_vel", r2.TWIST, "ros2msg", r2.MSGDEFS[r2.TWIST].encode(), "cdr")


def _f(x) -> Optional[float]:
    return None if x is None else float(x)


def _b(x) -> Optional[bool]:
    return None if x is None else bool(x)


def _feats(f) -> Optional[dict]:
    if f is None:
        return None
    return {"B_f": bool(f.B_f), "u_L": _f(f.u_L), "u_B": _f(f.u_B), "u_R": _f(f.u_R), "dl": _f(f.dl)}


def _dumps(obj: dict) -> bytes:
    return json.dumps(obj, separators=(",", ":")).encode()


_WHITE, _GREY = fm.Color(r=1, g=1, b=1, a=1), fm.Color(r=0.6, g=0.6, b=0.6, a=1)
_VERTEX_COLOUR = {"L": fm.Color(r=0.25, g=0.8, b=0.25, a=1), "B": _WHITE, "R": fm.Color(r=1, g=0.85, b=0, a=1)}
_MAGENTA, _BLACK = fm.Color(r=1, g=0, b=1, a=1), fm.Color(r=0, g=0, b=0, a=0.7)


class Encoder:
    """Turns cycles into (channel, bytes); one per run, shared by its sinks (it remembers the
    previous cycle, to log faults and transitions once)."""

    def __init__(self, cfg: Config, t0_ns: int):
        self.cfg = cfg
        self.t0_ns = t0_ns
        self._seen = -1
        self._prev_state, self._prev_fault = "", ""
        self._logs: list[tuple[int, str]] = []
        self._cache: dict = {}

    def log_time_ns(self, c: Cycle) -> int:
        return self.t0_ns + int(round(c.t_s * 1e9))

    def messages(self, c: Cycle, ros2: bool = False) -> list[tuple[ChannelSpec, bytes]]:
        """The cycle's messages (computed once per cycle and flavour)."""
        if c.index != self._seen:
            self._seen, self._cache = c.index, {}
            self._logs = self._transitions(c)
        if ros2 not in self._cache:
            self._cache[ros2] = self._encode(c, ros2)
        return self._cache[ros2]

    # ------------------------------------------------------------------ pieces
    def _transitions(self, c: Cycle) -> list[tuple[int, str]]:
        out = []
        if c.fault != self._prev_fault:
            if c.fault.startswith("recovering from "):  # healthy again, waiting runtime.resume_after_s
                out.append((fm.LogLevel.Info, c.fault))
            elif c.fault:
                out.append((fm.LogLevel.Error, f"fault: {c.fault}"))
            else:
                out.append((fm.LogLevel.Info, "resumed"))
        if c.state != self._prev_state:
            text = f"state {self._prev_state or '-'} -> {c.state}"
            if c.reason:
                text += f": {c.reason} ({c.detail})"
            out.append((fm.LogLevel.Warning if c.reason else fm.LogLevel.Info, text))
        self._prev_state, self._prev_fault = c.state, c.fault
        return out

    def _encode(self, c: Cycle, ros2: bool) -> list[tuple[ChannelSpec, bytes]]:
        ns = self.log_time_ns(c)
        stamp = fm.Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)
        out: list[tuple[ChannelSpec, bytes]] = []
        if c.frame is not None:
            out += self._camera(c, ns, stamp, ros2)
        if c.processed:
            det = c.detection
            out.append((FEATURES, _dumps({"cycle": c.index, "raw": _feats(getattr(det, "features", None)),
                                          "tracked": _feats(c.features), "kind": getattr(det, "kind", None) or None,
                                          "l_set_px": self.cfg.decision.l_set_px,
                                          "cam_rate_rad_s": float(c.cam_rate_rad_s)})))
        k = c.conditions
        out.append((STATE, _dumps({"cycle": c.index, "state": c.state, "c1": _b(getattr(k, "c1", None)),
                                   "c2": _b(getattr(k, "c2", None)), "c3": _b(getattr(k, "c3", None)),
                                   "c4": _b(getattr(k, "c4", None)), "c5": _b(getattr(k, "c5", None)),
                                   "side_metric_px": _f(getattr(k, "side_metric_px", None)),
                                   "fault": c.fault or None, "reason": c.reason, "detail": c.detail or None})))
        out.append((COMMANDS, _dumps({"cycle": c.index, "v_cm_s": float(c.v_cmd_cm_s), "w_rad_s": float(c.w_cmd_rad_s),
                                      "servo_deg": _f(c.servo_cmd_deg)})))
        if ros2:
            out.append((ROS2_TWIST, r2.twist(c.v_cmd_cm_s / 100.0, c.w_cmd_rad_s)))
        out.append((SERVO, _dumps({"cycle": c.index, "angle_deg": _f(c.servo_deg), "cmd_deg": _f(c.servo_cmd_deg)})))
        out.append((BASE, _dumps({"cycle": c.index, "v_cm_s": _f(c.fb_v_cm_s), "w_rad_s": _f(c.fb_w_rad_s),
                                  "contact": bool(c.contact), "estop": bool(c.estop), "fault": c.base_fault or None})))
        out.append((LOOP, _dumps({"cycle": c.index, "t_s": float(c.t_s), "dt_s": float(c.dt_s), "processed": c.processed,
                                  "reset": bool(c.reset), "cam_rate_rad_s": float(c.cam_rate_rad_s),
                                  "latency_ms": _f(c.latency_ms), "deadline_miss": bool(c.deadline_miss)})))
        for level, text in self._logs:
            out.append((LOG, fm.Log(timestamp=stamp, level=level, message=text, name="vdock").encode()))
        if c.true_pose is not None:
            x, y, h = c.true_pose
            out.append((TRUTH, _dumps({"cycle": c.index, "x_cm": float(x), "y_cm": float(y),
                                       "heading_deg": math.degrees(h)})))
            servo = c.servo_deg if c.servo_deg is not None else 0.0
            out.append((SCENE, scene_update(self.cfg, stamp, x, y, h, servo, bool(getattr(c.features, "B_f", False)))))
        return out

    def _camera(self, c: Cycle, ns: int, stamp, ros2: bool) -> list[tuple[ChannelSpec, bytes]]:
        img = np.ascontiguousarray(c.frame)
        h, w = img.shape[:2]
        cam = self.cfg.camera
        K = [cam.kx_px, 0.0, cam.u0_px, 0.0, cam.ky_px, cam.v0_px, 0.0, 0.0, 1.0]
        P = [cam.kx_px, 0.0, cam.u0_px, 0.0, 0.0, cam.ky_px, cam.v0_px, 0.0, 0.0, 0.0, 1.0, 0.0]
        R = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        D = [float(d) for d in cam.distortion]
        if ros2:
            out = [(ROS2_IMAGE, r2.image(ns, FRAME_ID, img)),
                   (ROS2_CALIBRATION, r2.camera_info(ns, FRAME_ID, w, h, D, K, R, P))]
        else:
            out = [(IMAGE, fm.RawImage(timestamp=stamp, frame_id=FRAME_ID, width=w, height=h, encoding="bgr8",
                                       step=w * 3, data=img.tobytes()).encode()),
                   (CALIBRATION, fm.CameraCalibration(timestamp=stamp, frame_id=FRAME_ID, width=w, height=h,
                                                      distortion_model="plumb_bob", D=D, K=K, R=R, P=P).encode())]
        if c.processed:
            out.append((ANNOTATIONS, self._annotations(c, stamp)))
        return out

    def _annotations(self, c: Cycle, stamp) -> bytes:
        """L, B, R, B's border line, the search window, the detection's kind and the state."""
        det = c.detection
        circles, points, texts = [], [], []
        raw = getattr(det, "raw", {}) if det is not None and det.features.B_f else {}
        for name, fit in raw.items():
            col = _VERTEX_COLOUR.get(name, _WHITE)
            circles.append(fm.CircleAnnotation(timestamp=stamp, position=fm.Point2(x=fit.u, y=fit.v), diameter=12,
                                               thickness=2, outline_color=col, fill_color=fm.Color()))
            texts.append(fm.TextAnnotation(timestamp=stamp, position=fm.Point2(x=fit.u + 8, y=fit.v - 8), text=name,
                                           font_size=14, text_color=col, background_color=fm.Color()))
        if "B" in raw:
            b = raw["B"]
            points.append(fm.PointsAnnotation(timestamp=stamp, type=fm.PointsAnnotationType.LineStrip, thickness=1.5,
                                              points=[fm.Point2(x=b.u, y=b.v), fm.Point2(x=b.u_bottom, y=b.v_bottom)],
                                              outline_color=_MAGENTA))
        win = getattr(det, "window", None)
        if win is not None:
            x0, y0, x1, y1 = (float(v) for v in win)
            points.append(fm.PointsAnnotation(timestamp=stamp, type=fm.PointsAnnotationType.LineLoop, thickness=1,
                                              points=[fm.Point2(x=x0, y=y0), fm.Point2(x=x1, y=y0),
                                                      fm.Point2(x=x1, y=y1), fm.Point2(x=x0, y=y1)],
                                              outline_color=_GREY))
        kind = getattr(det, "kind", "") or "-"
        how = "tracked" if getattr(det, "tracked", False) else ("window" if win is not None else "full frame")
        f = c.features
        dl = "-" if f is None or f.dl is None else f"{f.dl:.1f}"
        label = f"{c.state}  {kind} ({how})  dl={dl}  v={c.v_cmd_cm_s:.1f} w={c.w_cmd_rad_s:.3f}"
        texts.append(fm.TextAnnotation(timestamp=stamp, position=fm.Point2(x=6, y=18), text=label, font_size=14,
                                       text_color=_WHITE, background_color=_BLACK))
        return fm.ImageAnnotations(circles=circles, points=points, texts=texts).encode()

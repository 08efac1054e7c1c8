"""Telemetry: what the robot saw and did, per cycle, as Foxglove messages.

The loops hand one :class:`~vdock.telemetry.cycle.Cycle` per cycle to a sink;
:func:`open_sinks` builds the ones asked for: an MCAP recording
(``--record F.mcap``, ``mcap_file``) and a live Foxglove WebSocket view
(``--live [HOST:]PORT``, ``live``), both fed by one encoder (``messages``).
"""

from __future__ import annotations

import time
from typing import Optional

from vdock.config import Config
from vdock.errors import InputError
from vdock.telemetry.cycle import Cycle, Sink, Sinks, WithTruePose, decision_fields

__all__ = ["Cycle", "Sink", "Sinks", "WithTruePose", "decision_fields", "add_arguments", "open_sinks", "sinks_from_args"]


def add_arguments(p, pace: bool = False) -> None:
    """``--record``, ``--ros2``, ``--live`` (and, for producers without a clock, ``--live-speed``)."""
    from vdock.argtypes import MAX_SPEED_FACTOR, address, number, path

    p.add_argument("--record", type=path, metavar="F.mcap",
                   help="record every cycle (frames, detections, state, commands) "
                   "as MCAP, for `vdock replay` and Foxglove")
    p.add_argument("--ros2", action="store_true", help="with --record: the camera and the body command with ROS 2 "
                   "schemas (sensor_msgs/Image, CameraInfo, geometry_msgs/Twist)")
    p.add_argument("--live", nargs="?", type=address, const="127.0.0.1:8765", metavar="[HOST:]PORT",
                   help="serve the same channels to Foxglove over WebSocket (default 127.0.0.1:8765)")
    if pace:
        p.add_argument("--live-speed", type=number(0, MAX_SPEED_FACTOR), default=1.0, metavar="X",
                       help="with --live: run at X times real time so it can be watched (0: as fast as it can)")


def open_sinks(cfg: Config, record: Optional[str] = None, live: Optional[str] = None, ros2: bool = False,
               force: bool = False, pace: Optional[float] = None, source: str = "",
               control: str = "supervisor", realtime: bool = False) -> Optional[Sink]:
    """The sinks for ``--record`` and ``--live`` (None when neither is asked for), on a worker
    thread. ``control`` tells replay what decided: the supervisor, or Algorithm 1 alone
    (``vdock video``, open loop). ``realtime``: the producer never waits for telemetry (cycles
    it cannot take are dropped and counted); otherwise it waits and nothing is lost."""
    if not record and not live:
        return None
    from vdock.telemetry.messages import Encoder

    enc = Encoder(cfg, time.time_ns())
    sinks: list = []
    try:
        if live:  # first: a port in use must not leave a recording behind
            from vdock.telemetry.live import LiveServer
            sinks.append(LiveServer(live, enc, pace=pace))
        if record:
            from vdock.telemetry.mcap_file import McapRecorder
            sinks.append(McapRecorder(record, cfg, enc, ros2=ros2, force=force, source=source,
                                      control=control))
    except BaseException:
        for s in sinks:
            s.close()
        raise
    from vdock.telemetry.background import Background

    return Background(sinks[0] if len(sinks) == 1 else Sinks(sinks), drop_when_full=realtime)


def sinks_from_args(cfg: Config, args, source: str, control: str = "supervisor",
                    realtime: bool = False) -> Optional[Sink]:
    """:func:`open_sinks` from the command line of ``add_arguments``."""
    if args.ros2 and not args.record:
        raise InputError("--ros2 needs --record F.mcap")
    speed = getattr(args, "live_speed", None)  # (bounded by add_arguments)
    return open_sinks(cfg, args.record, args.live, args.ros2, args.force, pace=speed or None, source=source,
                      control=control, realtime=realtime)

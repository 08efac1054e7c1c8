"""One control cycle as the loops hand it to telemetry, and the sink interface.

The runtime loop, the simulation and ``vdock video`` build one :class:`Cycle`
per cycle and pass it to a :class:`Sink`; the MCAP recorder and the live
Foxglove server are sinks, so nothing in the loops knows about either.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Optional, Protocol, Sequence

import numpy as np

from vdock.features import Features


@dataclass
class Cycle:
    """What one cycle saw, decided and sent (None where that cycle had none)."""

    index: int
    t_s: float
    dt_s: float
    state: str
    v_cmd_cm_s: float = 0.0
    w_cmd_rad_s: float = 0.0
    servo_cmd_deg: Optional[float] = None
    processed: bool = True  # vision and control ran (False in a fault cycle: the base was stopped)
    frame: Optional[np.ndarray] = None  # BGR uint8, the very pixels vision saw
    detection: object = None  # vdock.vision.detector.Detection: raw features and image geometry
    features: Optional[Features] = None  # tracked: what control saw
    conditions: object = None  # vdock.control.decision.Conditions (C1-C5)
    reason: Optional[str] = None  # failure reason once the docking ended without docking
    detail: str = ""
    servo_deg: Optional[float] = None  # servo angle read back
    cam_rate_rad_s: float = 0.0
    contact: bool = False  # the contact signal control was given
    fb_v_cm_s: Optional[float] = None  # base feedback
    fb_w_rad_s: Optional[float] = None
    estop: bool = False
    base_fault: str = ""
    fault: str = ""  # the watchdog's cause, when this cycle is a fault cycle
    latency_ms: Optional[float] = None
    deadline_miss: bool = False
    reset: bool = False  # the tracker was reset before this cycle (resumed after a fault)
    true_pose: Optional[tuple[float, float, float]] = None  # sim: x_cm, y_cm, heading_rad
    cache: dict = field(default_factory=dict, repr=False)  # encoded messages, shared by the sinks


class Sink(Protocol):
    """Receives every cycle; ``close`` finishes whatever it writes or serves (``complete``: the
    run ended and was not interrupted; None: judged by whether an exception is on its way)."""

    def cycle(self, c: Cycle) -> None: ...

    def close(self, complete: Optional[bool] = None) -> None: ...


class Sinks:
    """Several sinks as one: each cycle goes to all, in order."""

    def __init__(self, sinks: Sequence[Sink]):
        self.sinks = list(sinks)

    def cycle(self, c: Cycle) -> None:
        for s in self.sinks:
            s.cycle(c)

    def close(self, complete: Optional[bool] = None) -> None:
        for s in self.sinks:
            s.close(complete)


def decision_fields(sup, idle_label: str = "Idle") -> dict:
    """The supervisor's side of a cycle: state label, C1-C5, and the failure reason once it ended
    (an idle service loop has no supervisor: ``idle_label``, no conditions)."""
    if sup is None:
        return {"state": idle_label, "conditions": None, "reason": None, "detail": ""}
    out = sup.outcome
    return {"state": sup.label, "conditions": sup.dm.conditions,
            "reason": out.reason.value if out is not None and out.reason else None,
            "detail": out.detail if out is not None else ""}


class WithTruePose:
    """A sink that adds the simulated robot's true pose (x_cm, y_cm, heading_rad) to each cycle."""

    def __init__(self, sink: Sink, pose: Callable[[], tuple[float, float, float]]):
        self.sink, self.pose = sink, pose

    def cycle(self, c: Cycle) -> None:
        c.true_pose = self.pose()
        self.sink.cycle(c)

    def close(self, complete: Optional[bool] = None) -> None:
        self.sink.close(complete)

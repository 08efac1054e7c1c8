"""Closed-loop docking simulation with explicit time: features -> decision -> pose refresher.

The feature source is pluggable: the analytic virtual camera (the paper's
image-infor virtual machine) or the rendered camera with the real detector.
Time advances by ``sim.dt_s`` per cycle; no clock is read.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Optional, Protocol

from vdock.config import Config
import numpy as np

from vdock.control.decision import State
from vdock.control.supervisor import DockingSupervisor, Failure
from vdock.features import Features
from vdock.geometry import wrap_deg
from vdock.sim.disturbance import Disturbance, DisturbedSource, SimServo
from vdock.sim.pose_refresher import RobotState, refresh
from vdock.sim.scenario import Scenario
from vdock.sim.virtual_camera import VirtualCamera


class FeatureSource(Protocol):
    """What the simulated robot 'sees' each cycle."""

    def features(self, robot: RobotState, servo_deg: float, t_s: float, dt_s: float) -> Features: ...


class AnalyticSource:
    """The paper's virtual camera: exact features from the pose."""

    def __init__(self, cfg: Config):
        self.cam = VirtualCamera(cfg)

    def features(self, robot: RobotState, servo_deg: float, t_s: float, dt_s: float) -> Features:
        return self.cam.observe(robot.x_cm, robot.y_cm, robot.heading_rad, servo_deg)


LOG_FIELDS = ("t_s", "x_cm", "y_cm", "heading_deg", "servo_deg", "state", "B_f", "u_L", "u_B", "u_R", "dl",
              "v_cmd_cm_s", "w_cmd_rad_s", "servo_cmd_deg", "v_cm_s", "w_rad_s", "event")


@dataclass
class SimResult:
    scenario: str
    camera: str
    docked: bool
    t_end_s: float
    final: RobotState
    rows: list[dict] = field(default_factory=list)
    states: list[tuple[str, float]] = field(default_factory=list)  # (state label, t_start_s)
    reason: Optional[str] = None
    detail: str = ""
    retries: int = 0
    events: list = field(default_factory=list)  # (t_s, text) from the supervisor
    undocked: bool = False
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def exit_code(self) -> int:
        if self.docked or self.undocked:
            return 0
        return Failure(self.reason).exit_code if self.reason else 1

    def summary(self) -> dict:
        return {
            "scenario": self.scenario,
            "camera": self.camera,
            "docked": self.docked,
            "t_docked_s": round(self.t_end_s, 3) if self.docked else None,
            "t_end_s": round(self.t_end_s, 3),
            "reason": self.reason,
            "detail": self.detail,
            "retries": self.retries,
            "undocked": self.undocked,
            "start_pose": {"x_cm": self.start[0], "y_cm": self.start[1], "heading_deg": self.start[2]},
            "final_pose": {"x_cm": round(self.final.x_cm, 3), "y_cm": round(self.final.y_cm, 3),
                           "heading_deg": round(wrap_deg(math.degrees(self.final.heading_rad)), 3)},
            "states": [{"state": s, "t_start_s": round(t, 3)} for s, t in self.states],
            "events": [{"t_s": round(t, 3), "event": e} for t, e in self.events],
            "cycles": len(self.rows),
        }


def _r(x: Optional[float], nd: int = 3) -> Optional[float]:
    return None if x is None else round(float(x), nd)


DOCKED_HEADING_DEG = 90.0  # facing the marker (+y_g): the heading the charging contact closes at (_contact)


def is_docked_pose(cfg: Config, x_cm: float, y_cm: float, heading_deg: Optional[float] = None) -> bool:
    """In the station: past the park line (by at most the dock's depth), within the entrance;
    with ``heading_deg``, also facing the marker within the contact's heading tolerance."""
    bx, s = cfg.benchmark.vertex_b_cm[0], cfg.sim
    return (s.park_line_y_cm <= y_cm <= s.park_line_y_cm + s.dock_depth_cm
            and abs(x_cm - bx) <= s.entrance_half_width_cm
            and (heading_deg is None or abs(wrap_deg(heading_deg - DOCKED_HEADING_DEG)) <= s.contact_heading_deg))


def inside_mother(cfg: Config, x_cm: float, y_cm: float) -> str:
    """Where in the mother robot the pose is ('' when the robot can stand there): past the park
    line outside the entrance is its hull; deeper than the dock is the mother itself."""
    s = cfg.sim
    if y_cm <= s.park_line_y_cm:
        return ""
    if abs(x_cm - cfg.benchmark.vertex_b_cm[0]) > s.entrance_half_width_cm:
        return (f"inside the mother robot's hull (y > {s.park_line_y_cm:g} cm outside the entrance, "
                f"|x| > {s.entrance_half_width_cm:g} cm)")
    if y_cm > s.park_line_y_cm + s.dock_depth_cm:
        return f"inside the mother robot, {y_cm - s.park_line_y_cm:g} cm past the park line (the dock is " \
               f"{s.dock_depth_cm:g} cm deep)"
    return ""


def check_scenario(cfg: Config, sc: Scenario, start_name: str) -> None:
    """Refuse a start or a drag that puts the robot inside the mother robot, naming it."""
    from vdock.errors import InputError

    poses = [(start_name, sc.start)] + [(f"the drag at {e.t_s:g} s", e.drag_to) for e in sc.events if e.drag_to]
    for name, (x, y, h) in poses:
        where = inside_mother(cfg, x, y)
        if where:
            raise InputError(f"refused: {name} ({x:g}, {y:g}, {h:g}) is {where}")


def _hull(cfg: Config, r: RobotState) -> RobotState:
    """The mother robot's hull: outside the entrance the robot cannot pass the park line."""
    if r.y_cm > cfg.sim.park_line_y_cm and abs(r.x_cm - cfg.benchmark.vertex_b_cm[0]) > cfg.sim.entrance_half_width_cm:
        return RobotState(r.x_cm, cfg.sim.park_line_y_cm, r.heading_rad, 0.0, r.w_rad_s)
    return r


def _contact(cfg: Config, r: RobotState) -> bool:
    """The charging contact: past the park line, in the entrance and well aligned."""
    s = cfg.sim
    return (r.y_cm >= s.park_line_y_cm and abs(r.x_cm - cfg.benchmark.vertex_b_cm[0]) <= s.contact_lateral_cm
            and abs(wrap_deg(math.degrees(r.heading_rad) - DOCKED_HEADING_DEG)) <= s.contact_heading_deg)


def _cycle(k: int, t: float, dt: float, sup: DockingSupervisor, cmd, f: Features, source, servo: float,
           contact: bool, robot: RobotState):
    """The cycle for telemetry: what the (rendered) camera saw, the decision, the true pose."""
    from vdock.telemetry import Cycle, decision_fields

    return Cycle(k, t, dt, v_cmd_cm_s=cmd.v_cm_s, w_cmd_rad_s=cmd.w_rad_s, servo_cmd_deg=cmd.servo_deg,
                 frame=getattr(source, "last_frame", None), detection=getattr(source, "last_detection", None),
                 features=f, servo_deg=servo, cam_rate_rad_s=getattr(source, "last_rate", 0.0), contact=contact,
                 fb_v_cm_s=robot.v_cm_s, fb_w_rad_s=robot.w_rad_s,
                 true_pose=(robot.x_cm, robot.y_cm, robot.heading_rad), **decision_fields(sup))


def simulate(cfg: Config, scenario: Scenario, source: Optional[FeatureSource] = None, camera_name: str = "analytic",
             on_cycle: Optional[Callable[[dict, Features], None]] = None, keep_rows: bool = True,
             disturbance: Optional[Disturbance] = None, undock: bool = False,
             drag_clamp: Optional[Callable[[float, float], tuple[float, float]]] = None,
             sink=None) -> SimResult:
    """Run one docking (or undocking) of ``scenario``; stop when the supervisor is done
    or at ``sim.t_max_s``. ``sink`` (vdock.telemetry) receives every cycle."""
    sim = cfg.sim
    dist = disturbance or Disturbance()
    source = source or AnalyticSource(cfg)
    if dist != Disturbance(seed=dist.seed):
        tracker = None
        if isinstance(source, AnalyticSource) and cfg.tracker.enabled:
            from vdock.vision.tracker import FeatureTracker
            tracker = FeatureTracker(cfg)  # the rendered source has its own
        source = DisturbedSource(source, dist, tracker)
    rng = np.random.default_rng(dist.seed + 7919)
    x, y, h = scenario.start
    robot = RobotState(x, y, math.radians(h))
    servo_model = SimServo(scenario.servo_deg, dist)
    servo = scenario.servo_deg
    sup = DockingSupervisor(cfg, servo)
    if undock:
        sup.start_undock()
    events = list(scenario.events)
    rows: list[dict] = []
    states: list[tuple[str, float]] = []
    frozen_until = -1.0
    last_f: Optional[Features] = None
    dt = sim.dt_s
    n_max = int(math.ceil(sim.t_max_s / dt))
    t = 0.0
    for k in range(n_max + 1):
        t = k * dt
        note = []
        while events and events[0].t_s <= t + 1e-9:
            ev = events.pop(0)
            note.append(ev.describe())
            if ev.rotate_deg is not None:
                robot.heading_rad += math.radians(ev.rotate_deg)
            elif ev.drag_to is not None:
                robot = RobotState(ev.drag_to[0], ev.drag_to[1], math.radians(ev.drag_to[2]))
            elif ev.drag_by is not None:
                nx, ny = robot.x_cm + ev.drag_by[0], robot.y_cm + ev.drag_by[1]
                if drag_clamp is not None:
                    nx, ny = drag_clamp(nx, ny)
                robot = RobotState(nx, ny, robot.heading_rad)
            elif ev.freeze_camera_s is not None:
                frozen_until = t + ev.freeze_camera_s
            elif ev.fault is not None:
                sup.fault(ev.fault)
        if last_f is not None and t < frozen_until:
            f = last_f
        else:
            f = source.features(robot, servo, t, dt)
        last_f = f
        contact = sup.dm.state == State.PARKING and _contact(cfg, robot)
        cmd = sup.step(f, servo, dt, contact)
        label = sup.label
        if not states or states[-1][0] != label:
            states.append((label, t))
        row = {"t_s": round(t, 4), "x_cm": robot.x_cm, "y_cm": robot.y_cm,
               "heading_deg": wrap_deg(math.degrees(robot.heading_rad)), "servo_deg": servo,
               "state": label, "B_f": int(f.B_f), "u_L": _r(f.u_L), "u_B": _r(f.u_B), "u_R": _r(f.u_R),
               "dl": _r(f.dl), "v_cmd_cm_s": cmd.v_cm_s, "w_cmd_rad_s": cmd.w_rad_s, "servo_cmd_deg": cmd.servo_deg,
               "v_cm_s": robot.v_cm_s, "w_rad_s": robot.w_rad_s, "event": "; ".join(note)}
        if keep_rows:
            rows.append(row)
        if on_cycle is not None:
            on_cycle(row, f)
        if sink is not None:
            sink.cycle(_cycle(k, t, dt, sup, cmd, f, source, servo, contact, robot))
        if sup.done:
            break
        v, w = cmd.v_cm_s, cmd.w_rad_s
        if dist.slip > 0:
            k_slip = 1.0 - rng.uniform(0.0, dist.slip)
            v, w = v * k_slip, w * k_slip
        robot = refresh(robot, v, w, dt, sim.t_v_s, sim.t_w_s, sim.substeps)
        servo = servo_model.step(cmd.servo_deg, dt)
        robot = _hull(cfg, robot)
    out = sup.outcome
    if out is None:
        reason, detail = Failure.TIMEOUT.value, f"simulation ended at t_max = {sim.t_max_s:.0f} s"
        docked = undocked = False
        retries = sup.retries
    else:
        reason = out.reason.value if out.reason else None
        detail, docked, undocked, retries = out.detail, out.docked, out.undocked, out.retries
    return SimResult(scenario.name, camera_name, docked, t, robot, rows, states, reason, detail, retries,
                     list(sup.events), undocked, tuple(scenario.start))

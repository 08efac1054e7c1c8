"""The simulated robot as devices: a world (pose, servo, commands) and the three
interfaces over it, so ``vdock run`` can drive a simulated robot exactly as it
drives the real one.  The world advances only when told (``advance(dt)``):
sim time stays explicit, the runtime loop owns the clock.
"""

from __future__ import annotations

import math
import threading
from typing import Optional

import numpy as np

from vdock.config import Config
from vdock.drivers.interfaces import Base, BaseFeedback, CameraSource, PanServo, StampedFrame
from vdock.sim.nuisance import Nuisance
from vdock.sim.pose_refresher import RobotState, refresh
from vdock.sim.real_light import SiteCamera
from vdock.sim.renderer import Renderer
from vdock.sim.scenario import Scenario


class World:
    """Pose of the simulated robot, its pan servo and what the base was last told."""

    def __init__(self, cfg: Config, scenario: Scenario, seed: int = 0):
        self.cfg = cfg
        x, y, h = scenario.start
        self.robot = RobotState(x, y, math.radians(h))
        self.servo_deg = scenario.servo_deg
        self.servo_goal_deg = scenario.servo_deg
        self.servo_speed_deg_s: Optional[float] = None  # set by an emulated servo (its Profile Velocity)
        self.cmd_v = 0.0
        self.cmd_w = 0.0
        self.t = 0.0
        self.events = list(scenario.events)
        self.lock = threading.RLock()
        self.estop = False
        self.log: list[str] = []

    def command(self, v_cm_s: float, w_rad_s: float) -> None:
        with self.lock:
            self.cmd_v, self.cmd_w = v_cm_s, w_rad_s

    def contact(self) -> bool:
        from vdock.sim.runner import _contact

        with self.lock:
            return _contact(self.cfg, self.robot)

    def advance(self, dt: float) -> None:
        """Move the world on by ``dt``: scenario events, the pose refresher, the servo."""
        from vdock.sim.runner import _hull

        s = self.cfg.sim
        with self.lock:
            self.t += dt
            while self.events and self.events[0].t_s <= self.t + 1e-9:
                ev = self.events.pop(0)
                self.log.append(f"{self.t:.2f} {ev.describe()}")
                if ev.rotate_deg is not None:
                    self.robot.heading_rad += math.radians(ev.rotate_deg)
                elif ev.drag_to is not None:
                    self.robot = RobotState(ev.drag_to[0], ev.drag_to[1], math.radians(ev.drag_to[2]))
                elif ev.drag_by is not None:
                    self.robot = RobotState(self.robot.x_cm + ev.drag_by[0], self.robot.y_cm + ev.drag_by[1],
                                            self.robot.heading_rad)
            v, w = (0.0, 0.0) if self.estop else (self.cmd_v, self.cmd_w)
            self.robot = _hull(self.cfg, refresh(self.robot, v, w, dt, s.t_v_s, s.t_w_s, s.substeps))
            speed = self.servo_speed_deg_s if self.servo_speed_deg_s is not None else self.cfg.servo.speed_deg_s
            step = speed * dt
            d = self.servo_goal_deg - self.servo_deg
            self.servo_deg = self.servo_goal_deg if abs(d) <= step else self.servo_deg + math.copysign(step, d)


class SimCamera(CameraSource):
    """Renders the world's view on demand; sensor noise keeps frames from being identical."""

    def __init__(self, world: World, seed: int = 0, noise_sigma: float = 1.5):
        self.world = world
        self.site = SiteCamera.of(world.cfg, seed)  # real light when cfg.sim.real_light > 0
        self.renderer = Renderer(self.site.cfg, seed=seed)
        self.rng = np.random.default_rng(seed + 11)
        self.noise = noise_sigma
        self.seq = 0
        self.frozen = False  # fault injection: repeat the last frame
        self.ended = False  # fault injection: no more frames
        self._last: Optional[StampedFrame] = None
        self.clock = None  # set by the runtime loop: stamps frames in its time

    def latest(self) -> Optional[StampedFrame]:
        if self.ended:
            return self._last
        if self.frozen and self._last is not None:
            return self._last
        w = self.world
        with w.lock:
            r, servo = RobotState(**w.robot.__dict__), w.servo_deg
        if self.site.light.severity > 0:
            img = self.renderer.render(r.x_cm, r.y_cm, r.heading_rad, servo, light=self.site.light,
                                       blur_px=self.site.blur_px(r.w_rad_s, w.cfg.camera.kx_px))
        else:
            nz = Nuisance(noise_sigma=self.noise, seed=int(self.rng.integers(1 << 31)))
            img = self.renderer.render(r.x_cm, r.y_cm, r.heading_rad, servo, nz)
        self.seq += 1
        stamp = self.clock.now() if self.clock is not None else w.t
        self._last = StampedFrame(img, stamp, self.seq)
        return self._last

    def describe(self) -> str:
        c = self.world.cfg.camera
        return f"sim camera: {c.width_px}x{c.height_px}, {c.fps:.0f} fps (rendered)"


class SimServoDevice(PanServo):
    def __init__(self, world: World):
        self.world = world
        self.fail: Optional[str] = None  # fault injection

    def set_angle_deg(self, angle_deg: float) -> None:
        self._check()
        c = self.world.cfg.servo
        with self.world.lock:
            self.world.servo_goal_deg = max(c.min_deg, min(c.max_deg, angle_deg))

    def read_angle_deg(self) -> float:
        self._check()
        with self.world.lock:
            return self.world.servo_deg

    def hold(self) -> None:
        with self.world.lock:
            self.world.servo_goal_deg = self.world.servo_deg

    def _check(self) -> None:
        if self.fail:
            from vdock.drivers.interfaces import DeviceError
            raise DeviceError("servo sim", self.fail)

    def describe(self) -> str:
        return f"sim servo at {self.world.servo_deg:+.1f} deg"


class SimBaseDevice(Base):
    def __init__(self, world: World):
        self.world = world
        self.seq = 0
        self.silent = False  # fault injection

    def send(self, v_cm_s: float, w_rad_s: float) -> None:
        self.world.command(v_cm_s, w_rad_s)

    def feedback(self) -> BaseFeedback:
        w = self.world
        if not self.silent:
            self.seq += 1
        with w.lock:
            return BaseFeedback(w.robot.v_cm_s, w.robot.w_rad_s, w.estop, "", w.contact(), self.seq)

    def describe(self) -> str:
        return "sim base: normal" if not self.world.estop else "sim base: E-STOP"

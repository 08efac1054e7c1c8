"""vdock.drivers: the servo, base and camera drivers, chosen by name from config.

Like python-can's interfaces: one module per protocol, ``make_servo``,
``make_base`` and ``make_camera`` pick one by ``servo.protocol``,
``base.protocol`` and ``camera.source``.  "sim" picks the simulated robot,
which needs a :class:`vdock.sim.world.World`.
"""

from __future__ import annotations

from typing import Optional

from vdock.config import Config
from vdock.drivers.interfaces import Base, CameraSource, DeviceError, PanServo


def make_servo(cfg: Config, world=None) -> PanServo:
    p = cfg.servo.protocol
    if p == "dynamixel2":
        from vdock.drivers.servo.dynamixel2 import Dynamixel2Servo
        return Dynamixel2Servo(cfg.servo)
    if p == "maestro":
        from vdock.drivers.servo.maestro import MaestroServo
        return MaestroServo(cfg.servo)
    if p == "sim":
        if world is None:
            raise DeviceError("servo sim", "servo.protocol sim needs the simulated robot (--backend sim)")
        from vdock.sim.world import SimServoDevice
        return SimServoDevice(world)
    raise DeviceError("servo", f"unknown protocol {p!r}")  # pragma: no cover - config validates


def make_base(cfg: Config, world=None) -> Base:
    p = cfg.base.protocol
    if p == "agilex":
        from vdock.drivers.base.can_base import AgileXBase
        return AgileXBase(cfg.base)
    if p == "dbc":
        from vdock.drivers.base.can_base import DbcBase
        return DbcBase(cfg.base)
    if p == "sim":
        if world is None:
            raise DeviceError("base sim", "base.protocol sim needs the simulated robot (--backend sim)")
        from vdock.sim.world import SimBaseDevice
        return SimBaseDevice(world)
    raise DeviceError("base", f"unknown protocol {p!r}")  # pragma: no cover


def make_camera(cfg: Config, world=None, source: Optional[str] = None) -> CameraSource:
    src = source if source is not None else cfg.camera.source
    if src == "sim":
        if world is None:
            raise DeviceError("camera sim", "camera.source sim needs the simulated robot (--backend sim)")
        from vdock.sim.world import SimCamera
        return SimCamera(world)
    from vdock.drivers.camera.opencv_camera import OpenCVCamera
    return OpenCVCamera(cfg.camera, src)

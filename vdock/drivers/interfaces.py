"""The hardware/sim boundary: a camera source, a pan servo, a base.

The drivers implement these; so does the simulated robot, so the runtime loop
cannot tell them apart.  Units: cm, cm/s, rad/s, degrees (servo, paper's sign:
eps_s > 0 turns the camera to the robot's left).
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Optional

import numpy as np


class DeviceError(Exception):
    """A device failed: timeout, bad answer, lost port, e-stop.  ``device`` names it."""

    def __init__(self, device: str, message: str):
        self.device = device
        super().__init__(f"{device}: {message}")


@dataclass
class StampedFrame:
    image: np.ndarray  # BGR uint8
    stamp_s: float  # capture time, monotonic clock of the source
    seq: int  # increases by one per captured frame


class CameraSource(abc.ABC):
    """Frames with capture timestamps; ``latest`` returns the newest, never a backlog."""

    @abc.abstractmethod
    def latest(self) -> Optional[StampedFrame]: ...

    def __iter__(self):
        while True:
            f = self.latest()
            if f is None:
                return
            yield f

    def describe(self) -> str:
        return type(self).__name__

    def close(self) -> None:
        pass


class PanServo(abc.ABC):
    @abc.abstractmethod
    def set_angle_deg(self, angle_deg: float) -> None: ...

    @abc.abstractmethod
    def read_angle_deg(self) -> float:
        """The angle read back from the device (what control sees)."""

    def hold(self) -> None:
        """Stay where it is (after a fault)."""

    def describe(self) -> str:
        return type(self).__name__

    def close(self) -> None:
        pass


@dataclass
class BaseFeedback:
    v_cm_s: float = 0.0
    w_rad_s: float = 0.0
    estop: bool = False
    fault: str = ""  # non-empty when the base reports a fault
    contact: bool = False  # docking contact / charging signal
    seq: int = 0  # increases with each feedback message
    odom_left_mm: Optional[int] = None
    odom_right_mm: Optional[int] = None
    warning: str = ""  # non-empty when the base warns (e.g. low battery): reported, docking goes on


class Base(abc.ABC):
    @abc.abstractmethod
    def send(self, v_cm_s: float, w_rad_s: float) -> None: ...

    @abc.abstractmethod
    def feedback(self) -> BaseFeedback: ...

    def stop(self) -> None:
        self.send(0.0, 0.0)

    def describe(self) -> str:
        return type(self).__name__

    def close(self) -> None:
        pass

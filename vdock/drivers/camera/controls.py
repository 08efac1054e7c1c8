"""Stable colours: lock a camera's exposure, gain and white balance through OpenCV capture properties.

The detector's colour classes are calibrated for one look of the marker; a camera that re-exposes
or re-balances as the robot turns moves them.  ``camera.exposure``, ``camera.gain`` and
``camera.white_balance_k`` set manual values (auto off first); ``camera.lock_auto`` turns auto
exposure and auto white balance off keeping the values the camera settled on.  Cameras differ in
what they allow: each request is set, read back and reported as accepted, adjusted (the camera
took another value) or ignored (refused, or not read back: a video file ignores them all).
``camera.pixel_format`` asks for the stream's format (YUYV rather than a webcam's default MJPG,
whose coarse chroma costs the detector accuracy), reported the same way.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Protocol

import cv2

from vdock.config import CameraConfig


class Capture(Protocol):
    def set(self, prop: int, value: float) -> bool: ...

    def get(self, prop: int) -> float: ...


@dataclass
class ControlResult:
    name: str  # what was asked, e.g. "exposure 120", "auto exposure off"
    outcome: str  # "accepted", "adjusted to X" or "ignored"

    def __str__(self) -> str:
        return f"{self.name} {self.outcome}"


def manual_exposure_value(backend: str) -> float:
    """CAP_PROP_AUTO_EXPOSURE's "manual" value: V4L2's V4L2_EXPOSURE_MANUAL is 1; DirectShow/MSMF use 0.25."""
    return 1.0 if backend == "V4L2" else 0.25


def _set(cap: Capture, prop: int, value: float, name: str) -> ControlResult:
    ok = cap.set(prop, value)
    got = cap.get(prop)
    if not ok or got == -1.0:  # OpenCV's "not supported" read-back
        return ControlResult(name, "ignored")
    if abs(got - value) <= 1e-3 * max(1.0, abs(value)):
        return ControlResult(name, "accepted")
    return ControlResult(name, f"adjusted to {got:g}")


def _current(cap: Capture, prop: int) -> Optional[float]:
    v = cap.get(prop)
    return None if v == -1.0 else v


def fourcc_text(code: float) -> str:
    """A FOURCC property's value as its four characters ("YUYV"); "" for none."""
    n = int(code) if code == code and code > 0 else 0
    return "".join(chr((n >> (8 * k)) & 0xFF) for k in range(4)).strip("\0 ") if n else ""


def apply_format(cap: Capture, cfg: CameraConfig) -> list[ControlResult]:
    """Ask for ``cfg.pixel_format`` (before the frame size: a V4L2 driver fits the size to the
    format), read it back and report it."""
    if cfg.pixel_format is None:
        return []
    name = f"pixel format {cfg.pixel_format}"
    ok = cap.set(cv2.CAP_PROP_FOURCC, float(cv2.VideoWriter_fourcc(*cfg.pixel_format)))
    got = fourcc_text(cap.get(cv2.CAP_PROP_FOURCC))
    if not ok or not got:
        return [ControlResult(name, "ignored")]
    return [ControlResult(name, "accepted" if got == cfg.pixel_format else f"adjusted to {got}")]


def apply_controls(cap: Capture, cfg: CameraConfig, backend: str) -> list[ControlResult]:
    """Set what the config asks for, in the order cameras need (auto off before a manual value)."""
    out: list[ControlResult] = []
    exposure = cfg.exposure
    if exposure is None and cfg.lock_auto:
        exposure = _current(cap, cv2.CAP_PROP_EXPOSURE)
        if exposure is None:
            out.append(ControlResult("exposure lock", "ignored"))
    if exposure is not None:
        out.append(_set(cap, cv2.CAP_PROP_AUTO_EXPOSURE, manual_exposure_value(backend), "auto exposure off"))
        out.append(_set(cap, cv2.CAP_PROP_EXPOSURE, exposure, f"exposure {exposure:g}"))
    if cfg.gain is not None:
        out.append(_set(cap, cv2.CAP_PROP_GAIN, cfg.gain, f"gain {cfg.gain:g}"))
    wb = cfg.white_balance_k
    if wb is None and cfg.lock_auto:
        wb = _current(cap, cv2.CAP_PROP_WB_TEMPERATURE)
        if wb is None:
            out.append(ControlResult("white balance lock", "ignored"))
    if wb is not None:
        out.append(_set(cap, cv2.CAP_PROP_AUTO_WB, 0.0, "auto white balance off"))
        out.append(_set(cap, cv2.CAP_PROP_WB_TEMPERATURE, wb, f"white balance {wb:g} K"))
    return out


def report(results: list[ControlResult]) -> str:
    """One phrase for a status line: "exposure 120 accepted, gain ignored" (empty: nothing asked)."""
    return ", ".join(str(r) for r in results)

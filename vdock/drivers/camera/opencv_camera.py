"""Camera capture with OpenCV: a device index, a video file or a GStreamer pipeline.

A capture thread keeps only the newest frame, so latency does not pile up;
each frame carries its capture time and a sequence number, and the source
says when frames stop coming (missing) or stop changing (frozen).  The pixel format,
exposure, gain and white balance are set as the config asks (controls.py);
``controls`` says what the camera accepted and ignored.
"""

from __future__ import annotations

import threading
import time
from typing import Optional

import cv2
import numpy as np
from vdock.config import CameraConfig
from vdock.drivers.camera.controls import apply_controls, apply_format, report
from vdock.drivers.interfaces import CameraSource, DeviceError, StampedFrame


MAX_DEVICE_INDEX = 10_000  # Linux has /dev/video0-255; OpenCV's older index + 100 x backend codes stay below


def device_index(source: str) -> Optional[int]:
    """The device index ``source`` names (``"0"``), None for a video file or a pipeline."""
    return int(source) if source.isascii() and source.isdigit() else None


def _open(source: str, cfg: CameraConfig) -> tuple[cv2.VideoCapture, list]:
    """The capture, its pixel format asked for first (controls.apply_format), then its size and rate."""
    index = device_index(source)
    if index is not None:
        if index > MAX_DEVICE_INDEX:  # (OpenCV takes a C int: a bigger one is its error, not "cannot open")
            raise DeviceError(f"camera {source}", f"cannot open: a device index is 0-{MAX_DEVICE_INDEX}")
        cap = cv2.VideoCapture(index)
    elif "!" in source:  # a GStreamer pipeline
        cap = cv2.VideoCapture(source, cv2.CAP_GSTREAMER)
    else:
        cap = cv2.VideoCapture(source)
    if not cap.isOpened():
        raise DeviceError(f"camera {source}", "cannot open")
    fmt = apply_format(cap, cfg)
    cap.set(cv2.CAP_PROP_FRAME_WIDTH, cfg.width_px)
    cap.set(cv2.CAP_PROP_FRAME_HEIGHT, cfg.height_px)
    cap.set(cv2.CAP_PROP_FPS, cfg.fps)
    return cap, fmt


def as_bgr(img: np.ndarray) -> tuple[Optional[np.ndarray], str]:
    """The frame as H x W x 3 uint8 BGR, or None and why not.

    A 4-channel frame (BGRA / BGRx from some pipelines) loses its alpha; a grey, 16-bit or
    raw Bayer frame cannot show the marker's colours and is refused rather than passed on
    for the detector to fail on.
    """
    if img.dtype != np.uint8:
        return None, f"frames are {img.dtype}, not 8-bit (set the camera's pixel_format)"
    if img.ndim == 3 and img.shape[2] == 3:
        return img, ""
    if img.ndim == 3 and img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2BGR), ""
    shape = "x".join(str(n) for n in img.shape)
    return None, f"frames are {shape}, not colour (H x W x 3 BGR; set the camera's pixel_format)"


class OpenCVCamera(CameraSource):
    def __init__(self, cfg: CameraConfig, source: Optional[str] = None, realtime_file: bool = True):
        self.cfg = cfg
        self.source = source if source is not None else cfg.source
        self.name = f"camera {self.source}"
        self.cap, fmt = _open(self.source, cfg)
        self.controls = fmt + apply_controls(self.cap, cfg, self.cap.getBackendName())
        self.is_file = device_index(self.source) is None and "!" not in self.source
        self._pace = 1.0 / (self.cap.get(cv2.CAP_PROP_FPS) or cfg.fps) if (self.is_file and realtime_file) else 0.0
        self._lock = threading.Lock()
        self._frame: Optional[StampedFrame] = None
        self._seq = 0
        self.ended = False
        self.error = ""  # why the stream ended, where it was not the end of a file
        self.frozen_count = 0  # consecutive identical frames
        self._prev_sig: Optional[bytes] = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="vdock-camera", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            t0 = time.monotonic()
            ok, img = self.cap.read()
            if not ok or img is None:
                self.ended = True
                return
            img, why = as_bgr(img)
            if img is None:
                self.error, self.ended = why, True
                return
            sig = img[::16, ::16].tobytes()
            with self._lock:
                self.frozen_count = self.frozen_count + 1 if sig == self._prev_sig else 0
                self._prev_sig = sig
                self._seq += 1
                self._frame = StampedFrame(img, time.monotonic(), self._seq)
            if self._pace:
                time.sleep(max(0.0, self._pace - (time.monotonic() - t0)))

    def latest(self) -> Optional[StampedFrame]:
        with self._lock:
            return self._frame

    def wait_first(self, timeout_s: float = 2.0) -> StampedFrame:
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            f = self.latest()
            if f is not None:
                return f
            if self.ended:
                break
            time.sleep(0.005)
        raise DeviceError(self.name, self.error or "no frame")

    def describe(self) -> str:
        f = self.latest()
        size = f"{f.image.shape[1]}x{f.image.shape[0]}" if f is not None else "no frame yet"
        fps = self.cap.get(cv2.CAP_PROP_FPS)
        locks = f"; {report(self.controls)}" if self.controls else ""
        return f"{self.name}: {size}, {fps:.0f} fps{locks}"

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        self.cap.release()

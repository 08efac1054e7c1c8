"""Frame -> features: the detector in a search window around the last detection
(full frame when that fails or nothing is tracked), then the Kalman tracker."""

from __future__ import annotations

from typing import Optional

import numpy as np

from vdock.config import Config
from vdock.features import Features
from vdock.vision.detector import Detection, MarkerDetector
from vdock.vision.tracker import FeatureTracker


class VisionPipeline:
    def __init__(self, cfg: Config):
        self.cfg = cfg
        self.detector = MarkerDetector(cfg)
        self.tracker = FeatureTracker(cfg)
        self.last: Optional[Detection] = None
        self.windowed = 0  # frames found inside the search window
        self.full = 0  # frames that needed the full frame

    def _window(self, cam_rate_rad_s: float, dt: float) -> Optional[tuple[int, int, int, int]]:
        if self.last is None or self.last.bbox is None:
            return None
        x0, y0, x1, y1 = self.last.bbox
        shift = cam_rate_rad_s * self.cfg.camera.kx_px * dt  # expected image motion of a turn
        m = self.cfg.detector.track_margin_px + 0.5 * (y1 - y0)
        lo, hi = min(0.0, shift), max(0.0, shift)
        return (int(x0 - m + lo), int(y0 - m), int(x1 + m + hi), int(y1 + m))

    def detect(self, img: np.ndarray, dt: float, cam_rate_rad_s: float = 0.0) -> Detection:
        win = self._window(cam_rate_rad_s, dt)
        det = self.detector.detect(img, win) if win is not None else None
        if det is None or not det.features.B_f:
            det = self.detector.detect(img)
            self.full += 1
        else:
            self.windowed += 1
        self.last = det if det.features.B_f else None
        return det

    def process(self, img: np.ndarray, dt: float, cam_rate_rad_s: float = 0.0) -> tuple[Features, Detection]:
        """Detect in ``img`` and update the tracker; returns (tracked features, raw detection)."""
        det = self.detect(img, dt, cam_rate_rad_s)
        return self.tracker.update(det.features, dt, cam_rate_rad_s), det

"""Frame -> features: the detector refining from the last frame's segments (no search) for up
to ``detector.track_frames`` frames, else searching a window around the last detection (the
full frame when that fails or nothing is tracked), then the Kalman tracker."""

from __future__ import annotations

from typing import Optional

import numpy as np

from vdock.config import Config
from vdock.features import Features
from vdock.vision.colour_adapt import ColourAdapter
from vdock.vision.detector import Detection, MarkerDetector
from vdock.vision.tracker import FeatureTracker


class VisionPipeline:
    def __init__(self, cfg: Config):
        self.cfg = cfg
        self.detector = MarkerDetector(cfg)
        self.tracker = FeatureTracker(cfg)
        self.last: Optional[Detection] = None
        self.tracked = 0  # frames refined from the last frame's segments
        self.windowed = 0  # frames found inside the search window
        self.full = 0  # frames that needed the full frame
        self._run = 0  # consecutive tracked frames
        self.adapter = ColourAdapter(cfg.detector) if cfg.detector.adapt else None

    def _window(self, cam_rate_rad_s: float, dt: float) -> Optional[tuple[int, int, int, int]]:
        if self.last is None or self.last.bbox is None:
            return None
        x0, y0, x1, y1 = self.last.bbox
        shift = cam_rate_rad_s * self.cfg.camera.kx_px * dt  # expected image motion of a turn
        m = self.cfg.detector.track_margin_px + 0.5 * (y1 - y0)
        lo, hi = min(0.0, shift), max(0.0, shift)
        return (int(x0 - m + lo), int(y0 - m), int(x1 + m + hi), int(y1 + m))

    def _shift_px(self, cam_rate_rad_s: float, dt: float) -> float:
        """Predicted image motion of B for a camera turning at ``cam_rate_rad_s`` (as the tracker's)."""
        cam = self.cfg.camera
        x = (self.last.features.u_B - cam.u0_px) / cam.kx_px
        return cam.kx_px * (1.0 + x * x) * cam_rate_rad_s * dt

    def detect(self, img: np.ndarray, dt: float, cam_rate_rad_s: float = 0.0) -> Detection:
        if self.last is not None and self._run < self.cfg.detector.track_frames:
            det = self.detector.track(img, self.last, self._shift_px(cam_rate_rad_s, dt))
            if det is not None:
                self._run += 1
                self.tracked += 1
                self.last = det
                return det
        self._run = 0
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
        if self.adapter is not None and self.adapter.observe(img, det, dt):
            a = self.adapter
            self.detector.set_colour_classes(a.lut() if a.adapted else None, a.sat_min() if a.adapted else None)
        return self.tracker.update(det.features, dt, cam_rate_rad_s), det

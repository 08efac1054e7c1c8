"""The rendered camera as a feature source for the closed-loop sim: renderer ->
detector -> tracker.  Optionally writes the annotated view as a video."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import cv2
import numpy as np

from vdock.config import Config
from vdock.errors import InputError
from vdock.fileio import check_given, shown, why_unwritable
from vdock.features import Features
from vdock.sim.nuisance import Nuisance
from vdock.sim.pose_refresher import RobotState
from vdock.sim.real_light import SiteCamera, detector_config
from vdock.sim.renderer import Renderer
from vdock.vision.annotate import annotate
from vdock.vision.pipeline import VisionPipeline
from vdock.vision.tracker import camera_rate


MP4_SUFFIXES = (".mp4", ".m4v", ".mov")  # written as mp4v; .avi as MJPG
VIDEO_SUFFIXES = (*MP4_SUFFIXES, ".avi")


def check_video_name(path: str | Path, flag: str) -> None:
    """Refuse, before any work, a video output whose name no writer here takes."""
    if check_given(path, flag).suffix.lower() not in VIDEO_SUFFIXES:
        raise InputError(f"{flag} {path}: name it .mp4 or .avi")


class VideoOut:
    """An mp4 (or avi) writer that refuses paths it cannot write."""

    def __init__(self, path: str | Path, size: tuple[int, int], fps: float):
        p = Path(path)
        if p.parent and not p.parent.exists():
            p.parent.mkdir(parents=True, exist_ok=True)
        fourcc = cv2.VideoWriter_fourcc(*("mp4v" if p.suffix.lower() in MP4_SUFFIXES else "MJPG"))
        self.w = cv2.VideoWriter(str(p), fourcc, fps, size)
        self.path, self.frames = p, 0
        if not self.w.isOpened():  # (the name was checked first: check_video_name)
            why = why_unwritable(p.parent) or "OpenCV cannot write this video"
            p.unlink(missing_ok=True)
            raise InputError(f"{shown(p)}: cannot write ({why})")

    def write(self, img: np.ndarray) -> None:
        self.w.write(img)
        self.frames += 1

    def close(self) -> None:
        """Finish the file and read it back: OpenCV says nothing when a write fails (a full disk
        leaves an mp4 without its index, an avi with fewer frames), so it is checked here."""
        if self.w is None:
            return
        self.w.release()
        self.w = None
        if self.frames == 0 or sys.exc_info()[0] is not None:  # (a run that failed: not kept anyway)
            return
        cap = cv2.VideoCapture(str(self.path), cv2.CAP_FFMPEG)  # (FFmpeg's reader is quiet on a damaged file)
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0) if cap.isOpened() else 0
        cap.release()
        if n < self.frames:
            why = why_unwritable(self.path.parent) or f"only {n} of its {self.frames} frames could be read back"
            raise InputError(f"{shown(self.path)}: cannot write ({why})")


class RenderedSource:
    """Renderer -> detector -> tracker for the closed-loop sim.  With ``cfg.sim.real_light`` > 0
    the run has one print and one light (:class:`vdock.sim.real_light.SiteCamera`) and each
    frame's motion blur comes from the camera's actual turn rate during the exposure."""

    def __init__(self, cfg: Config, seed: int = 0, nuisance: float = 0.5, video_path: Optional[str] = None,
                 clutter: int = 120):
        self.cfg = cfg
        self.site = SiteCamera.of(cfg, seed)
        self.renderer = Renderer(self.site.cfg, seed=seed, clutter=clutter)
        self.pipeline = VisionPipeline(detector_config(cfg, self.site.light.severity))
        self.rng = np.random.default_rng(seed + 1)
        self.nuisance_strength = nuisance
        self.base = Nuisance.random(np.random.default_rng(seed + 2), nuisance)  # fixed lighting for the run
        self._servo_prev: Optional[float] = None
        self.video = VideoOut(video_path, (cfg.camera.width_px, cfg.camera.height_px),
                              1.0 / cfg.sim.dt_s) if video_path else None
        self.last_frame: Optional[np.ndarray] = None
        self.last_detection = None
        self.last_rate = 0.0

    def frame(self, robot: RobotState, servo_deg: float, rate: float, dt: float) -> np.ndarray:
        if self.site.light.severity > 0:
            return self.renderer.render(robot.x_cm, robot.y_cm, robot.heading_rad, servo_deg, light=self.site.light,
                                        blur_px=self.site.blur_px(rate, self.cfg.camera.kx_px))
        nz = Nuisance(**{**self.base.__dict__})
        nz.seed = int(self.rng.integers(1 << 31))
        # motion blur from the camera's turn over a ~10 ms exposure
        nz.motion_blur_px = max(self.base.motion_blur_px, abs(rate) * self.cfg.camera.kx_px * 0.01)
        nz.jpeg_quality = 0
        return self.renderer.render(robot.x_cm, robot.y_cm, robot.heading_rad, servo_deg, nz)

    def features(self, robot: RobotState, servo_deg: float, t_s: float, dt_s: float) -> Features:
        prev = servo_deg if self._servo_prev is None else self._servo_prev
        rate = camera_rate(robot.w_rad_s, servo_deg, prev, dt_s)
        self._servo_prev = servo_deg
        img = self.frame(robot, servo_deg, rate, dt_s)
        feats, det = self.pipeline.process(img, dt_s, rate)
        self.last_frame, self.last_detection, self.last_rate = img, det, rate
        if self.video is not None:
            self.video.write(annotate(img, det, feats, (f"t={t_s:.1f}s",)))
        return feats

    def close(self) -> None:
        if self.video is not None:
            self.video.close()

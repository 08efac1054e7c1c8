"""Camera intrinsics from views of a chessboard or a ChArUco board (OpenCV).

Views that are blurred (variance of the Laplacian) or near-duplicates of a
kept view (their corners within ~2 % of the image diagonal) are rejected;
the report gives the RMS and per-view reprojection errors and how much of the
image the corners covered.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Optional

import cv2
import numpy as np

from vdock.calibration.camera_info import CameraInfo


@dataclass
class Board:
    kind: str = "chessboard"  # or "charuco"
    rows: int = 7  # squares
    cols: int = 10
    square_mm: float = 25.0

    @property
    def inner(self) -> tuple[int, int]:
        return (self.cols - 1, self.rows - 1)

    def object_points(self) -> np.ndarray:
        c, r = self.inner
        g = np.zeros((r * c, 3), np.float32)
        g[:, :2] = np.mgrid[0:c, 0:r].T.reshape(-1, 2) * self.square_mm
        return g

    def charuco(self):
        d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_5X5_100)
        return cv2.aruco.CharucoBoard((self.cols, self.rows), self.square_mm, 0.7 * self.square_mm, d)


@dataclass
class ViewResult:
    name: str
    used: bool
    why: str = ""
    error_px: Optional[float] = None


@dataclass
class Calibration:
    info: Optional[CameraInfo]
    rms_px: Optional[float]
    views: list = field(default_factory=list)
    coverage: float = 0.0  # share of an 8 x 6 grid of the image with at least one corner

    @property
    def used(self) -> int:
        return sum(v.used for v in self.views)


def sharpness(gray: np.ndarray) -> float:
    return float(cv2.Laplacian(gray, cv2.CV_64F).var())


def find_corners(gray: np.ndarray, board: Board) -> tuple[Optional[np.ndarray], Optional[np.ndarray]]:
    """(image points N x 2, object points N x 3) or (None, None)."""
    if board.kind == "chessboard":
        ok, corners = cv2.findChessboardCornersSB(gray, board.inner, flags=cv2.CALIB_CB_EXHAUSTIVE
                                                  | cv2.CALIB_CB_ACCURACY)
        if not ok:
            return None, None
        return corners.reshape(-1, 2).astype(np.float32), board.object_points()
    det = cv2.aruco.CharucoDetector(board.charuco())
    ch_corners, ch_ids, _, _ = det.detectBoard(gray)
    if ch_ids is None or len(ch_ids) < 6:
        return None, None
    obj = board.charuco().getChessboardCorners()[ch_ids.ravel()]
    return ch_corners.reshape(-1, 2).astype(np.float32), obj.astype(np.float32)


def calibrate(images: Iterable[tuple[str, np.ndarray]], board: Board, min_sharpness: float = 30.0,
              dup_frac: float = 0.02, min_views: int = 5) -> Calibration:
    kept_img, kept_obj, views, kept_pts = [], [], [], []
    size = None
    for name, img in images:
        gray = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        size = (gray.shape[1], gray.shape[0])
        pts, obj = find_corners(gray, board)
        if pts is None:
            views.append(ViewResult(name, False, "board not found"))
            continue
        x0, y0 = np.maximum(pts.min(0).astype(int), 0)
        x1, y1 = pts.max(0).astype(int)
        s = sharpness(gray[y0:y1 + 1, x0:x1 + 1])
        if s < min_sharpness:
            views.append(ViewResult(name, False, f"blurred (sharpness {s:.0f})"))
            continue
        diag = float(np.hypot(*size))
        dup = False
        for q in kept_pts:
            if len(q) == len(pts) and float(np.mean(np.hypot(*(q - pts).T))) < dup_frac * diag:
                dup = True
                break
        if dup:
            views.append(ViewResult(name, False, "near-duplicate of a kept view"))
            continue
        kept_img.append(pts.reshape(-1, 1, 2))
        kept_obj.append(obj.reshape(-1, 1, 3))
        kept_pts.append(pts)
        views.append(ViewResult(name, True))
    if len(kept_img) < min_views or size is None:
        return Calibration(None, None, views)
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(kept_obj, kept_img, size, None, None)
    i = 0
    for v in views:
        if v.used:
            proj, _ = cv2.projectPoints(kept_obj[i], rvecs[i], tvecs[i], K, dist)
            v.error_px = float(np.sqrt(np.mean(np.sum((proj - kept_img[i]) ** 2, axis=2))))
            i += 1
    allpts = np.concatenate(kept_pts)
    gx = np.clip((allpts[:, 0] / size[0] * 8).astype(int), 0, 7)
    gy = np.clip((allpts[:, 1] / size[1] * 6).astype(int), 0, 5)
    coverage = len(set(zip(gx.tolist(), gy.tolist()))) / 48.0
    return Calibration(CameraInfo(size[0], size[1], K, dist.ravel()[:5]), float(rms), views, coverage)

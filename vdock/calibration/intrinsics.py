"""Camera intrinsics from views of a chessboard, a ChArUco board or a circle grid (OpenCV).

Views that are blurred (variance of the Laplacian) or near-duplicates of a
kept view (their corners within ~2 % of the image diagonal) are rejected;
views of another image size refuse the calibration.  The report gives the RMS
and per-view reprojection errors and how much of the image the corners covered.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Optional

import cv2
import numpy as np

from vdock.calibration.camera_info import CameraInfo
from vdock.errors import InputError

KINDS = ("chessboard", "charuco", "circles", "acircles")
CIRCLE_GRIDS = ("circles", "acircles")


@dataclass
class Board:
    """A calibration target.  ``rows`` and ``cols`` count squares on a chessboard or ChArUco
    board and circles on a circle grid; ``square_mm`` is the square's side, or the circle
    spacing (for ``acircles``, OpenCV's: half the distance between neighbours in a row)."""

    kind: str = "chessboard"  # or "charuco", "circles", "acircles"
    rows: int = 7
    cols: int = 10
    square_mm: float = 25.0

    @classmethod
    def from_pattern(cls, kind: str, cols: int, rows: int, square_mm: float) -> "Board":
        """From OpenCV's patternSize, as OpenCV and ROS camera_calibration give it (``9x6``):
        inner corners of a chessboard or ChArUco board, circles of a circle grid."""
        extra = 0 if kind in CIRCLE_GRIDS else 1
        return cls(kind, rows + extra, cols + extra, square_mm)

    @property
    def inner(self) -> tuple[int, int]:
        """OpenCV's patternSize: (corners or circles across, down)."""
        if self.kind in CIRCLE_GRIDS:
            return (self.cols, self.rows)
        return (self.cols - 1, self.rows - 1)

    def describe(self) -> str:
        c, r = self.inner
        if self.kind in CIRCLE_GRIDS:
            return f"{self.kind} grid of {c}x{r} circles, spacing {self.square_mm:g} mm"
        return f"{self.kind} of {self.cols}x{self.rows} squares ({c}x{r} inner corners), {self.square_mm:g} mm squares"

    def object_points(self) -> np.ndarray:
        c, r = self.inner
        g = np.zeros((r * c, 3), np.float32)
        g[:, :2] = np.mgrid[0:c, 0:r].T.reshape(-1, 2) * self.square_mm
        if self.kind == "acircles":  # OpenCV's layout: every other row shifted by one spacing
            j, i = np.mgrid[0:c, 0:r].T.reshape(-1, 2).T
            g[:, 0], g[:, 1] = (2 * j + i % 2) * self.square_mm, i * self.square_mm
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


def _unmirror(pts: np.ndarray, pattern: tuple[int, int]) -> np.ndarray:
    """A symmetric grid's centres in an order seen from the front (rows run right of columns, as
    x and y do on the board): OpenCV may return the mirror image, which no pose can produce."""
    c, r = pattern
    g = pts.reshape(r, c, 2)
    across, down = g[0, -1] - g[0, 0], g[-1, 0] - g[0, 0]
    if across[0] * down[1] - across[1] * down[0] < 0:
        g = g[:, ::-1]
    return np.ascontiguousarray(g.reshape(-1, 2))


def _blob_detector(image_px: int, circles: int):
    """OpenCV's blob detector with the largest blob a circle of a grid in full view can be (its
    fixed 5000 px misses near circles in a large image; a much larger one takes in the background)."""
    p = cv2.SimpleBlobDetector_Params()
    p.filterByArea, p.minArea, p.maxArea = True, 8.0, max(5000.0, image_px / circles)
    return cv2.SimpleBlobDetector_create(p)


def find_corners(gray: np.ndarray, board: Board) -> tuple[Optional[np.ndarray], Optional[np.ndarray]]:
    """(image points N x 2, object points N x 3) or (None, None)."""
    if board.kind == "chessboard":
        ok, corners = cv2.findChessboardCornersSB(gray, board.inner, flags=cv2.CALIB_CB_EXHAUSTIVE
                                                  | cv2.CALIB_CB_ACCURACY)
        if not ok:
            return None, None
        return corners.reshape(-1, 2).astype(np.float32), board.object_points()
    if board.kind in CIRCLE_GRIDS:
        flags = cv2.CALIB_CB_SYMMETRIC_GRID if board.kind == "circles" else cv2.CALIB_CB_ASYMMETRIC_GRID
        blobs = _blob_detector(gray.size, board.inner[0] * board.inner[1])
        ok, centres = cv2.findCirclesGrid(gray, board.inner, flags=flags, blobDetector=blobs)
        if not ok:
            return None, None
        pts = centres.reshape(-1, 2).astype(np.float32)
        # OpenCV fills a circle it missed with a guess (or a neighbour's centre): every centre must be
        # a blob, and no two the same
        seen = np.array([k.pt for k in blobs.detect(gray)], np.float32).reshape(-1, 2)
        nn = (np.hypot(*(pts[:, None] - pts[None]).transpose(2, 0, 1)) + np.eye(len(pts)) * 1e9).min(1)
        to_blob = np.hypot(*(pts[:, None] - seen[None]).transpose(2, 0, 1)).min(1) if len(seen) else nn
        if nn.min() < 0.3 * np.median(nn) or to_blob.max() > 0.1 * np.median(nn):
            return None, None
        if board.kind == "circles":
            pts = _unmirror(pts, board.inner)
        return pts, board.object_points()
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
        if size is not None and (gray.shape[1], gray.shape[0]) != size:
            raise InputError(f"{name} is {gray.shape[1]}x{gray.shape[0]}, the views before it {size[0]}x{size[1]}: "
                             f"calibrate views of one camera mode (one image size) at a time")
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

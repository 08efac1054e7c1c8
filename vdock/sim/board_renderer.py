"""Rendered views of a calibration board through a known camera (intrinsics and
distortion), for testing the calibration and for trying it without a camera."""

from __future__ import annotations

import cv2
import numpy as np

from vdock.calibration.intrinsics import CIRCLE_GRIDS, Board


class BoardRenderer:
    def __init__(self, K: np.ndarray, dist: np.ndarray, size: tuple[int, int], board: Board, px_per_mm: float = 4.0):
        self.K, self.dist, self.size, self.board = K, np.asarray(dist, float), size, board
        self.ppm = px_per_mm
        w_mm, h_mm = board.cols * board.square_mm, board.rows * board.square_mm
        self.margin_mm = board.square_mm
        self.origin_mm = self.margin_mm + board.square_mm  # texture mm of the board frame's origin
        W, H = int((w_mm + 2 * self.margin_mm) * px_per_mm), int((h_mm + 2 * self.margin_mm) * px_per_mm)
        if board.kind in CIRCLE_GRIDS:  # black circles on white, the first centre at the origin
            pts = board.object_points()[:, :2]
            W, H = (int((pts.max(0)[k] + 2 * self.origin_mm) * px_per_mm) for k in (0, 1))
            tex = np.full((H, W), 255, np.uint8)
            sh = 4  # subpixel bits
            for x, y in (pts + self.origin_mm) * px_per_mm:
                cv2.circle(tex, (int(round(x * 2 ** sh)), int(round(y * 2 ** sh))),
                           int(round(0.35 * board.square_mm * px_per_mm * 2 ** sh)), 0, -1, cv2.LINE_AA, sh)
        elif board.kind == "charuco":
            sq = int(board.square_mm * px_per_mm)
            inner = board.charuco().generateImage((board.cols * sq, board.rows * sq), marginSize=0)
            tex = np.full((H, W), 255, np.uint8)
            m = int(self.margin_mm * px_per_mm)
            tex[m:m + inner.shape[0], m:m + inner.shape[1]] = inner
        else:
            tex = np.full((H, W), 255, np.uint8)
            sq = board.square_mm * px_per_mm
            m = self.margin_mm * px_per_mm
            for r in range(board.rows):
                for c in range(board.cols):
                    if (r + c) % 2 == 0:
                        x0, y0 = int(round(m + c * sq)), int(round(m + r * sq))
                        tex[y0:int(round(m + (r + 1) * sq)), x0:int(round(m + (c + 1) * sq))] = 0
        self.texture = cv2.cvtColor(tex, cv2.COLOR_GRAY2BGR)
        # distorted pixel -> ideal pixel, for remap
        w, h = size
        u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
        pts = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
        ideal = cv2.undistortPoints(pts, K, self.dist, P=K).reshape(h, w, 2)
        self.map_x, self.map_y = ideal[:, :, 0].astype(np.float32), ideal[:, :, 1].astype(np.float32)

    def render(self, rvec: np.ndarray, tvec: np.ndarray, background: int = 110) -> np.ndarray:
        """The board at pose (rvec, tvec) (board frame in mm, origin at the first inner corner)."""
        R, _ = cv2.Rodrigues(np.asarray(rvec, float))
        # texture pixel (x, y) -> board mm (x / ppm - margin - square, ...), inner corner 0 at the origin
        off = self.origin_mm
        A = np.array([[1 / self.ppm, 0, -off], [0, 1 / self.ppm, -off], [0, 0, 1.0]])
        H = self.K @ np.column_stack([R[:, 0], R[:, 1], np.asarray(tvec, float).ravel()]) @ A
        w, h = self.size
        big = cv2.warpPerspective(self.texture, H, (w, h), flags=cv2.INTER_AREA, borderMode=cv2.BORDER_CONSTANT,
                                  borderValue=(background,) * 3)
        return cv2.remap(big, self.map_x, self.map_y, cv2.INTER_LINEAR, borderValue=(background,) * 3)

    def random_views(self, n: int, seed: int = 0):
        rng = np.random.default_rng(seed)
        cx, cy = self.board.object_points()[:, :2].max(0) / 2  # the board's centre
        for i in range(n):
            rv = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-0.3, 0.3)])
            R, _ = cv2.Rodrigues(rv)
            z = rng.uniform(450, 800)
            shift = np.array([rng.uniform(-0.25, 0.25) * z, rng.uniform(-0.18, 0.18) * z, z])
            t = shift - R @ np.array([cx, cy, 0.0])
            yield f"view{i:02d}", self.render(rv, t)

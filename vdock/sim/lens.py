"""Pinhole projection with OpenCV's plumb-bob distortion (k1, k2, p1, p2, k3).

Vectorised over points; used by the renderer (ideal -> distorted pixels).
The detector goes the other way with ``cv2.undistortPoints``.
"""

from __future__ import annotations

import numpy as np

from vdock.geometry import distort_normalized


def project_camera_points(pc: np.ndarray, kx: float, ky: float, u0: float, v0: float,
                          dist: list[float] | None = None) -> np.ndarray:
    """Camera-frame points (N, 3) with z > 0 -> pixels (N, 2)."""
    x = pc[:, 0] / pc[:, 2]
    y = pc[:, 1] / pc[:, 2]
    if dist is not None and any(abs(c) > 0 for c in dist):
        x, y = distort_normalized(x, y, dist)
    return np.stack([u0 + kx * x, v0 + ky * y], axis=1)

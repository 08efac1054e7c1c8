"""ROS camera_info YAML (image_width, camera_matrix, distortion_coefficients, ...)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from vdock import yamlfile
from vdock.errors import ConfigError


@dataclass
class CameraInfo:
    width: int
    height: int
    K: np.ndarray
    dist: np.ndarray
    name: str = "vdock"

    def apply_to(self, cam) -> None:
        cam.width_px, cam.height_px = int(self.width), int(self.height)
        cam.kx_px, cam.ky_px = float(self.K[0, 0]), float(self.K[1, 1])
        cam.u0_px, cam.v0_px = float(self.K[0, 2]), float(self.K[1, 2])
        cam.distortion = [float(x) for x in (list(self.dist.ravel()) + [0.0] * 5)[:5]]

    def to_yaml(self) -> str:
        P = np.zeros((3, 4))
        P[:, :3] = self.K
        m = lambda a, r, c: {"rows": r, "cols": c, "data": [float(x) for x in np.asarray(a).ravel()]}  # noqa: E731
        d = {"image_width": int(self.width), "image_height": int(self.height), "camera_name": self.name,
             "camera_matrix": m(self.K, 3, 3), "distortion_model": "plumb_bob",
             "distortion_coefficients": m(np.asarray(self.dist).ravel()[:5], 1, 5),
             "rectification_matrix": m(np.eye(3), 3, 3), "projection_matrix": m(P, 3, 4)}
        return yaml.safe_dump(d, sort_keys=False)


def write_camera_info(info: CameraInfo, path: str | Path) -> None:
    """Write atomically (the caller has checked ``path`` with ``vdock.fileio.check_output``)."""
    from vdock.fileio import atomic_write_text
    atomic_write_text(path, info.to_yaml(), "--out")


def read_camera_info(path: str | Path) -> CameraInfo:
    p = Path(path)
    key = "camera.calibration_file"
    try:
        d = yamlfile.parse(yamlfile.read_text(p))
    except FileNotFoundError:
        raise ConfigError(key, f"{p}: no such file") from None
    except yamlfile.YamlProblem as exc:
        raise ConfigError(key, f"{p}: {exc}") from None
    except (UnicodeDecodeError, OSError) as exc:
        raise ConfigError(key, f"{p}: cannot read ({exc.__class__.__name__})") from None
    try:
        K = np.array(d["camera_matrix"]["data"], float).reshape(3, 3)
        dist = np.array(d["distortion_coefficients"]["data"], float)
        return CameraInfo(int(d["image_width"]), int(d["image_height"]), K, dist, str(d.get("camera_name", "")))
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigError(key, f"{p}: not a camera_info file ({exc.__class__.__name__}: {exc})") from None

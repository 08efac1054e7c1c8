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
    if not isinstance(d, dict):
        raise ConfigError(key, f"{p}: not a camera_info file (expected a mapping)")
    for field_, kinds in (("camera_name", (str, int, float)), ("distortion_model", (str,))):
        if field_ in d and not isinstance(d[field_], kinds):  # (never str() of what an alias bomb built)
            raise ConfigError(key, f"{p}: {field_}: expected a string, got {type(d[field_]).__name__}")
    for field_ in ("image_width", "image_height"):  # (int() would make 640.7 640)
        if field_ in d and (isinstance(d[field_], bool) or not isinstance(d[field_], int)):
            raise ConfigError(key, f"{p}: {field_}: expected an integer, got {yamlfile.brief(d[field_])}")
    model = d.get("distortion_model", "plumb_bob")
    if model not in DISTORTION_MODELS:
        raise ConfigError(key, f"{p}: distortion_model: {model[:40]!r} is not supported (vdock's lens model is "
                               f"{' or '.join(DISTORTION_MODELS)})")
    try:
        K = np.array(_numbers(d, "camera_matrix", 9, 9), float).reshape(3, 3)
        dist = np.array(_numbers(d, "distortion_coefficients", 0, MAX_COEFFICIENTS), float)
        info = CameraInfo(int(d["image_width"]), int(d["image_height"]), K, dist, str(d.get("camera_name", "")))
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigError(key, f"{p}: not a camera_info file ({exc.__class__.__name__}: {exc})") from None
    if np.any(dist[PLUMB_BOB:] != 0):  # k4-k6 and beyond: without them vdock would model the lens wrongly
        raise ConfigError(key, f"{p}: distortion_coefficients: {len(dist)} given, {len(dist) - PLUMB_BOB} beyond "
                               f"vdock's lens model (plumb_bob: k1 k2 p1 p2 k3) and not 0: "
                               f"{[float(x) for x in dist[PLUMB_BOB:]]}")
    info.dist = dist[:PLUMB_BOB]
    return info


PLUMB_BOB = 5  # k1 k2 p1 p2 k3: the coefficients of the lens model vdock has (camera.distortion)
# rational_polynomial (k1 k2 p1 p2 k3 k4 k5 k6) is taken when k4-k6 are 0; equidistant (fisheye) is another model
DISTORTION_MODELS = ("plumb_bob", "rational_polynomial")
MAX_COEFFICIENTS = 14  # OpenCV's most (k1-k6, s1-s4, tau_x, tau_y with p1 p2)


def _numbers(d: dict, name: str, least: int, most: int) -> list:
    """The ``data`` of the camera_info matrix ``name``: a list of ``least`` to ``most`` numbers
    (checked before numpy walks it: a YAML alias bomb is a short list of lists nested deep)."""
    data = d[name].get("data") if isinstance(d[name], dict) else None
    count = f"{most}" if least == most else f"{least}-{most}"
    if not (isinstance(data, list) and least <= len(data) <= most
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in data)):
        raise ValueError(f"{name}: expected data: a list of {count} numbers")
    return data

"""Write the rendered camera view from one pose (``vdock view --render``)."""

from __future__ import annotations

import math
from pathlib import Path

import cv2

from vdock.config import Config
from vdock.errors import InputError
from vdock.fileio import atomic_write_bytes, check_given, check_output
from vdock.sim.renderer import Renderer


def check_render(path: str, force: bool, inputs=()) -> Path:
    """Refuse a --render file name before anything is computed."""
    p = check_given(path, "--render")
    if p.suffix.lower() not in (".png", ".jpg", ".jpeg", ".bmp"):
        raise InputError(f"--render {p}: use a .png, .jpg or .bmp file name")
    return check_output(p, "--render", force, inputs)


def write_render(cfg: Config, x: float, y: float, heading_deg: float, servo_deg: float, path: str,
                 seed: int = 0) -> str:
    """Render the view and write it (atomically) to ``path``, checked by :func:`check_render`."""
    img = Renderer(cfg, seed=seed).render(x, y, math.radians(heading_deg), servo_deg)
    ok, data = cv2.imencode(Path(path).suffix.lower(), img)  # (in memory: a failed write is then Python's
    if not ok:  # OSError, said in one line, not libpng's own "Write Error" line beside vdock's)
        raise InputError(f"--render {path}: cannot encode the image")
    atomic_write_bytes(path, data.tobytes(), "--render")
    return str(path)

"""Write the rendered camera view from one pose (``vdock view --render``)."""

from __future__ import annotations

import math
from pathlib import Path

import cv2

from vdock.config import Config
from vdock.errors import InputError
from vdock.sim.renderer import Renderer


def write_render(cfg: Config, x: float, y: float, heading_deg: float, servo_deg: float, path: str,
                 seed: int = 0) -> str:
    p = Path(path)
    if p.suffix.lower() not in (".png", ".jpg", ".jpeg", ".bmp"):
        raise InputError(f"--render {p}: use a .png, .jpg or .bmp file name")
    img = Renderer(cfg, seed=seed).render(x, y, math.radians(heading_deg), servo_deg)
    p.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(p), img):
        raise InputError(f"--render {p}: cannot write")
    return str(p)

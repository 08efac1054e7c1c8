"""The sRGB transfer curve (IEC 61966-2-1): camera levels <-> linear light.

Light mixes linearly: a motion blur and a defocus average light, not the levels a
camera writes after its tone curve.  The detector locates blurred borders in
linear light (``camera.response``); the renderer blurs in it.
"""

from __future__ import annotations

import numpy as np

RESPONSES = ("srgb", "linear")  # camera.response: how a camera's levels follow the light


def decode(x):
    """sRGB values (0-1) -> linear light (0-1)."""
    x = np.asarray(x, np.float64)
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)


def encode(y):
    """Linear light (0-1) -> sRGB values (0-1)."""
    y = np.clip(np.asarray(y, np.float64), 0.0, None)
    return np.where(y <= 0.0031308, 12.92 * y, 1.055 * y ** (1 / 2.4) - 0.055)


def light_of_levels(response: str = "srgb") -> np.ndarray:
    """The linear light of each 8-bit level (256 float64, on a 0-255 scale) under ``response``:
    "srgb" (a webcam's tone curve) or "linear" (levels already proportional to light)."""
    if response not in RESPONSES:
        raise ValueError(f"camera response must be one of {', '.join(RESPONSES)}, got {response!r}")
    x = np.arange(256, dtype=np.float64)
    return x if response == "linear" else 255.0 * decode(x / 255.0)

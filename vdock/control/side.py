"""Eq. (1): which side of the entrance the camera is on, from u_L, u_B, u_R."""

from __future__ import annotations

from typing import Optional


def side_metric(u_L: Optional[float], u_B: float, u_R: Optional[float], width_px: float) -> float:
    """u_L + u_R - 2 u_B with eq. (1)'s substitutions: u_R = 0 and u_L = W when unseen."""
    uL = width_px if u_L is None else u_L
    uR = 0.0 if u_R is None else u_R
    return uL + uR - 2.0 * u_B


def v_side(u_L: Optional[float], u_B: float, u_R: Optional[float], width_px: float, dead_band_px: float) -> int:
    """+1 right of the entrance, -1 left, 0 in front (|metric| < dead band).

    Algorithm 1's line 10 prints u_0 for u_R; eq. (1) is what is meant (model.md).
    """
    m = side_metric(u_L, u_B, u_R, width_px)
    if abs(m) < dead_band_px:
        return 0
    return 1 if m > 0 else -1

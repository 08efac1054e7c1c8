"""S_AJ(eps_t, u_B): turn the servo toward a target in bounded steps, keeping B in view."""

from __future__ import annotations


def servo_adjust(current_deg: float, target_deg: float, u_B: float | None, u0_px: float,
                 step_deg: float, hold_px: float) -> float:
    """Next servo command.

    Moves at most ``step_deg`` toward ``target_deg`` per cycle, and holds while
    B is more than ``hold_px`` from the image centre (or not seen), so that the
    body's PID can turn the robot after the camera before B leaves the view.
    """
    if u_B is None or abs(u_B - u0_px) > hold_px:
        return current_deg
    delta = target_deg - current_deg
    if abs(delta) <= step_deg:
        return target_deg
    return current_deg + (step_deg if delta > 0 else -step_deg)

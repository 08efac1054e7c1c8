import math

import pytest

from vdock.sim.pose_refresher import RobotState, refresh


def _euler(s, v_m, w_m, dt, tv, tw, n=200000):
    x, y = s.x_cm, s.y_cm
    h = dt / n
    for k in range(n):
        t = (k + 0.5) * h
        vt = v_m + (s.v_cm_s - v_m) * math.exp(-t / tv)
        et = s.heading_rad + w_m * t + (s.w_rad_s - w_m) * tw * (1 - math.exp(-t / tw))
        x += h * vt * math.cos(et)
        y += h * vt * math.sin(et)
    return x, y


def test_matches_fine_integration():
    s = RobotState(10, -50, 0.3, 12.0, -0.4)
    r = refresh(s, 25.0, 0.9, 0.1, 0.1, 0.1, 20)
    x, y = _euler(s, 25.0, 0.9, 0.1, 0.1, 0.1)
    assert r.x_cm == pytest.approx(x, abs=1e-6) and r.y_cm == pytest.approx(y, abs=1e-6)


def test_first_order_velocity_and_heading():
    r = refresh(RobotState(0, 0, 0, 0, 0), 10.0, 1.0, 0.1, 0.1, 0.1)
    assert r.v_cm_s == pytest.approx(10 * (1 - math.exp(-1)))
    assert r.w_rad_s == pytest.approx(1 - math.exp(-1))
    assert r.heading_rad == pytest.approx(0.1 - 0.1 * (1 - math.exp(-1)))


def test_straight_line_steady_state():
    s = RobotState(0, 0, math.pi / 2, 5.0, 0.0)
    r = refresh(s, 5.0, 0.0, 0.1, 0.1, 0.1)
    assert r.x_cm == pytest.approx(0, abs=1e-12) and r.y_cm == pytest.approx(0.5)


def test_one_euler_step_would_be_wrong():
    """Eq. (9) is an integral: one Euler step per cycle differs by far more than our error."""
    s = RobotState(0, 0, 0, 0, 0)
    r = refresh(s, 30.0, 0.0, 0.1, 0.1, 0.1)
    assert r.x_cm == pytest.approx(30 * (0.1 - 0.1 * (1 - math.exp(-1))), abs=1e-6)
    assert abs(r.x_cm - 0.0) > 0.5  # the Euler step with v0 = 0 would not move at all

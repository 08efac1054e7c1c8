import math

import numpy as np
import pytest

from vdock.geometry import CameraPose, camera_from_world, ground_to_world, project_ground_point, wrap_deg

RNG = np.random.default_rng(3)


@pytest.mark.parametrize("i", range(20))
def test_closed_form_equals_paper_matrices(i):
    """Eq. (2)-(5) with 4x4 matrices and the closed form give the same pixel."""
    x, y = RNG.uniform(-300, 300), RNG.uniform(-300, -10)
    heading, servo = RNG.uniform(-math.pi, math.pi), RNG.uniform(-90, 90)
    px, py, pz = RNG.uniform(-10, 10), RNG.uniform(-5, 10), RNG.uniform(5, 20)
    h_c, h_f = 8.0, 15.0
    T = camera_from_world(x, y, heading, servo, h_c, h_f)
    pc = T @ np.append(ground_to_world(px, py, pz, h_f), 1.0)
    fast = CameraPose.of(x, y, heading, servo, h_c).to_camera(px, py, pz)
    assert np.allclose(pc[:3], fast, atol=1e-9)


def test_servo_positive_looks_left():
    # Robot at the origin facing +y; a point on its left (-x) is centred when the servo is +90.
    pose = CameraPose.of(0, 0, math.pi / 2, 90.0, 8.0)
    u, v, z = project_ground_point(pose, -50, 0, 8, 692.8, 692.8, 320, 240)
    assert z == pytest.approx(50) and u == pytest.approx(320) and v == pytest.approx(240)


def test_image_axes():
    # u grows to the right, v grows downward.
    pose = CameraPose.of(0, -100, math.pi / 2, 0.0, 8.0)
    u_right, v_up, _ = project_ground_point(pose, 10, 0, 18, 692.8, 692.8, 320, 240)
    assert u_right > 320 and v_up < 240


def test_wrap():
    assert wrap_deg(270) == -90 and wrap_deg(-180) == 180 and wrap_deg(540) == 180 and wrap_deg(10) == 10

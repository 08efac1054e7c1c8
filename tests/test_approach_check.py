"""A B whose border line does not grow as the robot drives toward it is not the marker."""

import math

import numpy as np
import pytest

from vdock.control.approach_check import ApproachCheck, expected_growth
from vdock.features import Features, Vertex
from vdock.sim.runner import AnalyticSource, simulate
from vdock.sim.scenario import Scenario

KY, BORDER = 554.0, 10.0  # px, cm: dl = KY BORDER / distance


def _drive(check: ApproachCheck, dl_of_s, v_cm_s: float = 20.0, dt_s: float = 0.1, noise: float = 0.0,
           seed: int = 0) -> list:
    """Feed ``check`` a drive at ``v_cm_s``; dl from the distance driven (cm, signed)."""
    rng = np.random.default_rng(seed)
    out, s = [], 0.0
    for _ in range(200):
        out.append(check.update(dl_of_s(s) * (1 + noise * rng.standard_normal()), v_cm_s, dt_s))
        s += v_cm_s * dt_s
        if out[-1] is not None:
            break
    return out


def test_expected_growth_is_the_distance_ratio():
    # 55.4 px is 100 cm away: 60 cm closer it is 2.5 times longer, 60 cm further 0.625 times
    assert expected_growth(55.4, 60.0, KY, BORDER) == pytest.approx(2.5)
    assert expected_growth(55.4, -60.0, KY, BORDER) == pytest.approx(0.625)
    assert expected_growth(55.4, 85.0, KY, BORDER) == pytest.approx(5.0)  # a drive to it: 4/5 of it


@pytest.mark.parametrize("d0_cm, v", [(400.0, 30.0), (180.0, 20.0), (60.0, -15.0)])
def test_the_marker_passes_driving_toward_it_or_away(d0_cm, v):
    """The marker's dl follows the distance; the verdict comes after 100 cm.  At 4 m (dl 14 px)
    with 1 px of noise a frame, as the noisy analytic evaluation has it, on 50 drives."""
    for seed in range(50):
        dl = lambda s: KY * BORDER / (d0_cm - s)  # noqa: E731
        check = ApproachCheck(KY, BORDER)
        out = _drive(check, dl, v_cm_s=v, noise=1.0 / dl(0.0), seed=seed)
        assert out[-1] is True and all(o is None for o in out[:-1])
        # its frames span 100 cm (the first one a cycle's drive in)
        assert 100.0 <= abs(check.travelled_cm) - abs(v) * 0.1 < 100.0 + abs(v) * 0.1


def test_a_far_target_that_keeps_its_size_fails():
    for seed in range(50):
        check = ApproachCheck(KY, BORDER)
        assert _drive(check, lambda s: 14.0, v_cm_s=30.0, noise=1.0 / 14, seed=seed)[-1] is False
    d0 = KY * BORDER / check.dl0_px  # where the marker would be, from the fitted line's start
    assert check.expected == pytest.approx(d0 / (d0 - (check.travelled_cm - 3.0)))  # (its first frame at 3 cm)


def test_standing_still_or_losing_b_gives_no_verdict():
    check = ApproachCheck(KY, BORDER)
    assert all(check.update(30.0, 0.0, 0.1) is None for _ in range(100))  # Aiming: no driving
    assert all(check.update(None, 20.0, 0.1) is None for _ in range(40))  # B not seen: no reference
    check.reset()
    assert check.travelled_cm == 0.0 and check.dl0_px is None


class _Poster:
    """The analytic camera plus a poster far behind the robot's start that passes for B: a
    border line of a constant 30 px (it is at infinity) at world bearing -90 deg, wherever the
    robot is, when the camera looks within 25 deg of it and the marker is not in view."""

    def __init__(self, cfg):
        self.real = AnalyticSource(cfg)
        self.cam = cfg.camera

    def features(self, robot, servo_deg, t_s, dt_s) -> Features:
        f = self.real.features(robot, servo_deg, t_s, dt_s)
        if f.B_f:
            return f
        off = math.remainder(math.radians(-90.0) - (robot.heading_rad + math.radians(servo_deg)), 2 * math.pi)
        if abs(off) > math.radians(25.0):
            return f
        u = self.cam.u0_px - self.cam.kx_px * math.tan(off)
        v = self.cam.v0_px - 40.0
        return Features(True, None, u, None, 30.0, {"L": None, "B": Vertex(u, v), "R": None})


def test_a_far_poster_that_passes_for_b_is_given_up_and_the_dock_found(cfg):
    """Starting with the poster in view and the dock behind, the robot drives toward the poster;
    its border line keeps 30 px over 100 cm, so it is not the marker: ignored, the search turns
    on and the robot docks.  Without the check it chases the poster to the timeout."""
    cfg.failure.total_timeout_s = 120.0
    sc = Scenario("poster", (30.0, -150.0, -90.0))
    res = simulate(cfg, sc, _Poster(cfg))
    assert res.docked, (res.reason, res.events)
    assert any("B not the marker" in e for _, e in res.events)
    cfg.failure.approach_check_cm = 0.0
    res = simulate(cfg, sc, _Poster(cfg))
    assert not res.docked and not any("B not the marker" in e for _, e in res.events)

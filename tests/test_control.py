
import pytest

from vdock.control.decision import DecisionMaker, State
from vdock.control.pid import PID
from vdock.control.servo_adjust import servo_adjust
from vdock.control.side import side_metric
from vdock.features import Features


def test_pid_terms():
    p = PID(2.0, 0.5, 0.1)
    assert p(1.0, 0.1) == pytest.approx(2.0 + 0.05)  # no derivative kick on the first sample
    assert p(2.0, 0.1) == pytest.approx(4.0 + 0.5 * 0.3 + 0.1 * 10)


def test_pid_limit_and_anti_windup():
    p = PID(1.0, 1.0, 0.0, limit=5.0)
    for _ in range(1000):
        assert p(100.0, 0.1) == 5.0
    assert p.integral <= 5.0  # did not wind up to 10000
    # once the error reverses, the output leaves saturation at once
    assert p(-1.0, 0.1) < 5.0


def test_pid_reset():
    p = PID(0, 1, 0)
    p(1, 1)
    p.reset()
    assert p.integral == 0 and p.prev_error is None


def test_servo_adjust_steps_and_holds():
    assert servo_adjust(0, -90, 320, 320, 3, 40) == -3
    assert servo_adjust(-88, -90, 330, 320, 3, 40) == -90
    assert servo_adjust(-30, -90, 400, 320, 3, 40) == -30  # B far from the centre: hold
    assert servo_adjust(-30, -90, None, 320, 3, 40) == -30  # B unseen: hold
    assert servo_adjust(-30, 0, 300, 320, 3, 40) == -27


def test_side_substitutions():
    assert side_metric(None, 320, 400, 640) == 640 + 400 - 640
    assert side_metric(240, 320, None, 640) == 240 - 640


def _f(u_B=320.0, dl=86.0, u_L=250.0, u_R=390.0):
    return Features(True, u_L, u_B, u_R, dl)


def test_blind_self_rotates_and_holds_servo(cfg):
    dm = DecisionMaker(cfg, initial_servo_deg=-30)
    c = dm.step(Features.none(), -30, 0.1)
    assert dm.state == State.BLIND and c.v_cm_s == 0 and c.w_rad_s == 1.0 and c.servo_deg == -30


def test_transitions_through_algorithm_1(cfg):
    dm = DecisionMaker(cfg)
    dm.step(_f(u_B=400), 0, 0.1)
    assert dm.state == State.AIMING
    dm.step(_f(u_B=320, dl=40), 0, 0.1)
    assert dm.state == State.ADISTANCE
    c = dm.step(_f(u_B=320, dl=40), 0, 0.1)
    assert c.v_cm_s > 0 and c.servo_deg == 0
    # at distance, to the right of the entrance (metric > 0): Atangent with V_side = +1
    c = dm.step(_f(u_B=320, dl=86.2, u_L=None, u_R=380), 0, 0.1)
    assert dm.state == State.ATANGENT and dm.v_side == 1 and c.v_cm_s == 0
    assert c.servo_deg == -cfg.decision.servo_step_deg  # S_AJ toward -90
    dm.step(_f(u_B=320, u_L=None, u_R=380), -90, 0.1)
    assert dm.state == State.AROUND
    c = dm.step(_f(u_B=320, u_L=None, u_R=380), -90, 0.1)
    assert c.v_cm_s == cfg.decision.v_set_cm_s and c.servo_deg == -90
    assert c.w_rad_s == pytest.approx(-cfg.decision.v_set_cm_s / cfg.decision.r_g_cm, abs=1e-9)
    dm.step(_f(u_B=320, u_L=250, u_R=390.5), -90, 0.1)  # metric 0.5 px: in front
    assert dm.state == State.AIMING
    dm.step(_f(u_B=320, u_L=250, u_R=390.5), 0, 0.1)
    assert dm.state == State.ADISTANCE
    c = dm.step(_f(u_B=320, dl=86.2, u_L=250, u_R=390.5), 0, 0.1)
    assert dm.state == State.PARKING and c.v_cm_s == cfg.decision.v_set_cm_s
    c = dm.step(Features.none(), 0, 0.1)  # the last ~20 cm are blind: Parking goes on straight
    assert dm.state == State.PARKING and c.w_rad_s == 0 and c.v_cm_s == cfg.decision.v_set_cm_s


def test_parking_goes_blind_once_b_nears_the_frames_top(cfg):
    """A B within decision.parking_blind_v_px of the top is about to leave the view (its black band
    cut by the frame): Parking stops steering then, and does not steer again when a "B" is seen
    lower down afterwards (near the dock that is a segment's end, not B)."""
    from vdock.features import Vertex

    def at(u, v):
        f = _f(u_B=u, dl=150.0)
        f.vertices = {"B": Vertex(u, v)}
        return f

    dm = DecisionMaker(cfg)
    dm.restart(State.PARKING)
    assert dm.step(at(360.0, 60.0), 0, 0.1).w_rad_s != 0  # B well in view: steered
    assert dm.step(at(360.0, cfg.decision.parking_blind_v_px - 1), 0, 0.1).w_rad_s == 0
    c = dm.step(at(400.0, 60.0), 0, 0.1)
    assert dm.state == State.PARKING and c.w_rad_s == 0 and c.v_cm_s == cfg.decision.v_set_cm_s


def test_around_ends_when_side_metric_crosses_zero(cfg):
    dm = DecisionMaker(cfg)
    dm.state, dm.v_side = State.AROUND, 1
    dm.step(_f(u_B=320, u_L=250, u_R=380), -90, 0.1)  # metric -10: stepped over the dead band
    assert dm.state == State.AIMING


def test_lost_b_goes_blind_except_parking(cfg):
    for s in (State.AIMING, State.ADISTANCE, State.ATANGENT, State.AROUND):
        dm = DecisionMaker(cfg)
        dm.state = s
        dm.step(Features.none(), 0, 0.1)
        assert dm.state == State.BLIND


def test_around_left_side_turns_counter_clockwise(cfg):
    dm = DecisionMaker(cfg)
    dm.state, dm.v_side = State.AROUND, -1
    c = dm.step(_f(u_B=320, u_L=250, u_R=None), 90, 0.1)
    assert c.servo_deg == 90 and c.w_rad_s == pytest.approx(5 / 40)

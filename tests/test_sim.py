
import pytest

from vdock.sim.runner import simulate
from vdock.sim.scenario import Scenario, builtin


def _labels(res):
    return [s for s, _ in res.states]


def _assert_docked_well(res):
    assert res.docked, res.summary()
    f = res.summary()["final_pose"]
    assert abs(f["x_cm"]) <= 1.0
    assert abs(f["heading_deg"] - 90.0) <= 2.0


def test_simulation_1(cfg):
    res = simulate(cfg, builtin("sim1"))
    _assert_docked_well(res)
    states = _labels(res)
    assert states[0] == "Blind"
    blind = res.states[1][1] - res.states[0][1]
    assert blind == pytest.approx(3.7, abs=0.3)
    seq = [s for s in states if s not in ("Docked", "Gate")]  # the paper's six states
    assert "Gate" in states and states.index("Gate") == states.index("Parking") - 1  # the near-dock gate
    assert seq[:6] == ["Blind", "Aiming", "Adistance", "Atangent", "Around", "Aiming"]
    assert seq[-1] == "Parking" and (len(seq) == 7 or seq[6] == "Adistance") and len(seq) <= 8
    # dl rises to about l_set in Adistance and stays steady in Around
    around = [r["dl"] for r in res.rows if r["state"] == "Around"]
    assert max(around) - min(around) < 2.0 and abs(sum(around) / len(around) - 86) < 1.5
    # it faced away: Blind turned counter-clockwise
    assert res.rows[10]["w_cmd_rad_s"] == cfg.decision.w_self_rad_s


def test_simulation_2(cfg):
    res = simulate(cfg, builtin("sim2"))
    _assert_docked_well(res)
    by_t = {round(r["t_s"], 1): r for r in res.rows}
    assert by_t[9.4]["state"] == "Adistance" and by_t[9.5]["state"] == "Adistance"
    assert by_t[9.4]["B_f"] == 1 and abs(by_t[9.4]["u_B"] - 320) > 20  # u_B swings after the kick...
    assert abs(by_t[12.0]["u_B"] - 320) < 2  # ...and returns to 320
    assert by_t[21.8]["state"] == "Around"  # the drag comes in Around, as in the paper
    assert by_t[21.9]["state"] == "Blind" and by_t[21.9]["B_f"] == 0


@pytest.mark.parametrize("start", [
    (200, -120, 150),    # S1
    (-200, -120, 30),    # S2
    (40, -250, 100),     # S3
    (0, -150, 90),       # straight ahead
    (-30, -300, 75),     # S3, far
    (120, -60, 170),     # S1, near the wedge-side limit
])
def test_starts_in_every_area_dock(cfg, start):
    _assert_docked_well(simulate(cfg, Scenario("t", start)))


def test_dock_out_of_view_found_by_self_rotation(cfg):
    res = simulate(cfg, Scenario("away", (-100, -200, -60)))
    assert res.rows[0]["B_f"] == 0 and res.states[0][0] == "Blind"
    _assert_docked_well(res)


def test_gives_up_at_t_max(cfg):
    cfg.sim.t_max_s = 5
    res = simulate(cfg, builtin("sim1"))
    assert not res.docked and res.reason == "timeout" and res.t_end_s == pytest.approx(5.0)
    assert res.exit_code == 12


def test_freeze_event_repeats_features(cfg):
    from vdock.sim.scenario import Event
    sc = Scenario("f", (0, -150, 90), events=[Event(1.0, freeze_camera_s=0.5)])
    res = simulate(cfg, sc)
    frozen = [r["dl"] for r in res.rows if 1.0 <= r["t_s"] < 1.5]
    assert len(set(frozen)) == 1 and res.docked

"""Failure handling: each typed reason forced on purpose, the retry path, undocking."""

import json
import subprocess
import sys

import pytest
from clitools import cli_here

from vdock.sim.runner import simulate
from vdock.sim.scenario import Event, Scenario, builtin


def test_dock_not_found(cfg):
    cfg.decision.w_self_rad_s = 0.0  # cannot turn to look
    cfg.failure.reposition_cm = 0.0
    cfg.failure.blind_timeout_s = 5.0
    res = simulate(cfg, Scenario("away", (0, -150, -90)))
    assert not res.docked and res.reason == "dock_not_found" and res.exit_code == 10
    assert res.t_end_s == pytest.approx(5.0, abs=0.3)


def test_lost_during_approach(cfg):
    cfg.failure.reposition_cm = 0.0
    cfg.failure.lost_timeout_s = 4.0
    cfg.decision.w_self_rad_s = 0.0
    sc = Scenario("lost", (0, -150, 90), events=[Event(3.0, drag_to=(0, -150, -90))])
    res = simulate(cfg, sc)
    assert res.reason == "lost_during_approach" and res.exit_code == 11


def test_total_timeout(cfg):
    cfg.failure.total_timeout_s = 10.0
    res = simulate(cfg, builtin("sim1"))
    assert res.reason == "timeout" and res.t_end_s == pytest.approx(10.0, abs=0.2) and res.exit_code == 12


def test_state_timeout_retries_then_fails(cfg):
    cfg.failure.adistance_timeout_s = 2.0  # sim1's Adistance takes ~11 s
    cfg.failure.max_retries = 1
    res = simulate(cfg, builtin("sim1"))
    assert res.reason == "timeout" and res.retries == 1
    assert any("retry 1/1 after timeout" in e for _, e in res.events)


def test_gate_failed(cfg):
    cfg.failure.gate_lateral_cm = 0.001
    cfg.failure.max_retries = 0
    res = simulate(cfg, builtin("sim1"))
    assert res.reason == "gate_failed" and res.exit_code == 13
    assert "Parking" not in [s for s, _ in res.states]  # the gate stopped it before Parking


def test_no_contact(cfg):
    cfg.sim.contact_lateral_cm = 1e-6  # the contact never closes
    cfg.failure.max_retries = 0
    cfg.failure.parking_timeout_s = 12.0
    res = simulate(cfg, builtin("sim1"))
    assert res.reason == "no_contact" and res.exit_code == 14


def test_driver_fault_stops_the_robot(cfg):
    res = simulate(cfg, Scenario("f", (0, -150, 90), events=[Event(4.0, fault="servo: no answer")]))
    assert res.reason == "driver_fault" and res.exit_code == 15 and "servo" in res.detail
    last = res.rows[-1]
    assert last["v_cmd_cm_s"] == 0 and last["w_cmd_rad_s"] == 0


def test_forced_gate_failure_then_successful_retry(cfg):
    base = simulate(cfg, builtin("sim1"))
    t_gate = next(t for s, t in base.states if s == "Gate")
    # shove the robot 6 cm sideways as it stops at the gate
    sc = Scenario("shove", (300, -230, -90), events=[Event(t_gate + 0.05, drag_by=(6.0, 0.0))])
    res = simulate(cfg, sc)
    assert any("gate" in e and "fail" in e for _, e in res.events)
    assert any("retry 1/2 after gate_failed" in e for _, e in res.events)
    f = res.summary()["final_pose"]
    assert res.docked and res.retries == 1 and abs(f["x_cm"]) <= 1 and abs(f["heading_deg"] - 90) <= 2
    labels = [s for s, _ in res.states]
    assert labels.count("Gate") == 2 and "Backout" in labels


def test_search_sweeps_the_servo_before_turning(cfg):
    cfg.failure.search_sweep = True
    res = simulate(cfg, Scenario("away", (0, -150, -90)))
    blind = [r for r in res.rows if r["state"] == "Blind"]
    first_turn = next(i for i, r in enumerate(blind) if r["w_cmd_rad_s"] != 0)
    servos = [r["servo_cmd_deg"] for r in blind[:first_turn]]
    assert max(servos) == pytest.approx(90) and min(servos) == pytest.approx(-90)
    assert res.docked


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "vdock.cli", *args], capture_output=True, text=True, cwd=cwd)


def test_undock_and_refusals(tmp_path):
    r = _cli("undock", "--out", str(tmp_path / "u"))
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "u" / "summary.json").read_text())
    assert s["undocked"] and abs(s["final_pose"]["y_cm"] + 40) < 3  # backed out to about R_g
    r = cli_here("undock", "--start=100,-100,90", "--out", tmp_path / "u2")  # the refusals in-process
    assert r.returncode == 2 and "refused: not docked" in r.stderr and r.stderr.count("\n") == 1
    r = cli_here("sim", "--camera", "analytic", "--start=0,1,90", "--out", tmp_path / "s")
    assert r.returncode == 2 and "already docked" in r.stderr


def test_failure_reason_in_summary_and_exit_status(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("failure: {total_timeout_s: 5}\n")
    r = _cli("sim", "--camera", "analytic", "--config", str(cfg), "--out", str(tmp_path / "o"), "--no-plots")
    assert r.returncode == 12
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["docked"] is False and s["reason"] == "timeout"

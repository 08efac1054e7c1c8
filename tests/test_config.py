import subprocess
import sys

import pytest

from vdock import config
from vdock.errors import ConfigError


def test_defaults_are_the_papers_tables(cfg):
    c, b, d, s = cfg.camera, cfg.benchmark, cfg.decision, cfg.sim
    assert (c.width_px, c.height_px, c.u0_px, c.v0_px, c.kx_px, c.ky_px, c.height_cm) == (640, 480, 320, 240,
                                                                                          692.8, 692.8, 8)
    assert b.vertex_b_cm == [0, 0] and b.vertex_l_cm == [-5, 5] and b.vertex_r_cm == [5, 5]
    assert (b.height_cm, b.border_cm) == (15, 5)
    assert (d.w_self_rad_s, d.r_g_cm, d.l_set_px, d.v_set_cm_s) == (1.0, 40, 86, 5)
    assert (d.pid_w.kp, d.pid_w.ki, d.pid_w.kd) == (0.005, 0.01, 0.0001)
    assert (d.pid_v.kp, d.pid_v.ki, d.pid_v.kd) == (2, 0.1, 0.05)
    assert (s.dt_s, s.t_v_s, s.t_w_s) == (0.1, 0.1, 0.1)


def test_user_file_overrides_a_subset(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("decision:\n  l_set_px: 90\n  pid_v: {limit: 20}\nsim: {dt_s: 0.05}\n")
    c = config.load(p)
    assert c.decision.l_set_px == 90.0 and c.decision.pid_v.limit == 20 and c.sim.dt_s == 0.05
    assert c.decision.pid_v.kp == 2.0 and c.camera.kx_px == 692.8  # untouched


@pytest.mark.parametrize("text,key", [
    ("decision: {lset: 3}\n", "decision.lset"),
    ("decision: {pid_v: {kp: abc}}\n", "decision.pid_v.kp"),
    ("sim: {dt_s: -1}\n", "sim.dt_s"),
    ("sim: {substeps: 2.5}\n", "sim.substeps"),
    ("camera: {distortion: [1, 2]}\n", "camera.distortion"),
    ("benchmark: {colours: {red: [300, 0, 0]}}\n", "benchmark.colours.red[0]"),
    ("decision: {reset_pid_on_state_change: 1}\n", "decision.reset_pid_on_state_change"),
    ("camera: 5\n", "camera"),
    ("base: {send_deadline_s: 0.6}\n", "base.send_deadline_s"),  # not under the base's own 500 ms
    ("base: {protocol: agilex}\nruntime: {rate_hz: 5}\n", "base.send_deadline_s"),  # < 1.5 loop periods
    ("base: {model: husky}\n", "base.model"),
    ("camera: {white_balance_k: 0}\n", "camera.white_balance_k"),
    ("[1, 2]\n", "(top level)"),
    ("a: [\n", "(yaml)"),
])
def test_bad_values_name_the_key(tmp_path, text, key):
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError) as ei:
        config.load(p)
    assert ei.value.key == key
    assert "\n" not in str(ei.value)


def test_missing_file():
    with pytest.raises(ConfigError, match="no such file"):
        config.load("/nonexistent/vdock.yaml")


def test_show_round_trips(tmp_path):
    text = config.dump_yaml(config.Config())
    p = tmp_path / "all.yaml"
    p.write_text(text)
    assert config.load(p) == config.Config()


def test_cli_bad_config_is_one_line_exit_2(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("decision: {c4_px: 0}\n")
    r = subprocess.run([sys.executable, "-m", "vdock.cli", "config", "show", "--config", str(p)],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "decision.c4_px" in r.stderr and "Traceback" not in r.stderr

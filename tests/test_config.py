import subprocess
import sys

import pytest
from clitools import cli_here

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
    # a focal length no camera of the image's size has (a field of view over 170 deg): crashed the renderer
    ("camera: {kx_px: 0.001, ky_px: 0.001}\n", "camera.kx_px"),
    ("camera: {kx_px: 27.9, ky_px: 27.9}\n", "camera.kx_px"),  # 640 px across: 28 px at least
    ("camera: {ky_px: 0.01}\n", "camera.ky_px"),
    ("camera: {width_px: 4096, u0_px: 2048, kx_px: 170, ky_px: 170}\n", "camera.kx_px"),  # 179 px at 4096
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


def _numeric_fields(cls=config.Config, prefix=""):
    import dataclasses
    import typing

    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = config._is_optional(hints[f.name])[1]
        if dataclasses.is_dataclass(tp):
            yield from _numeric_fields(tp, f"{prefix}{f.name}.")
        elif tp in (int, float, list):
            yield f"{prefix}{f.name}", f.metadata


IN_VALIDATE = {"camera.u0_px", "camera.v0_px", "servo.direction"}  # bounded by their class's validate()


def test_every_number_has_an_upper_bound():
    """A count, duration, gain or distance beyond its bound is surely a mistake: none is unbounded."""
    unbounded = [k for k, m in _numeric_fields() if m.get("hi") is None and not m.get("choices")
                 and k not in IN_VALIDATE]
    assert unbounded == []


@pytest.mark.parametrize("text,key,needle", [
    ("failure: {max_retries: 1000000000000}\n", "failure.max_retries", "must be <= 100, got 1000000000000"),
    ("failure: {total_timeout_s: 1e300}\n", "failure.total_timeout_s", "must be <= 86400.0"),
    ("failure: {gate_dwell_cycles: 100000000}\n", "failure.gate_dwell_cycles", "must be <= 1000"),
    ("decision: {pid_w: {kp: 1e200}}\n", "decision.pid_w.kp", "must be <= 10000.0"),
    ("tracker: {max_missed: 10000000000}\n", "tracker.max_missed", "must be <= 1000"),
    ("camera: {distortion: [0, 0, 0, 0, 1e9]}\n", "camera.distortion[4]", "must be <= 1000.0"),
    ("sim: {park_line_y_cm: -1e9}\n", "sim.park_line_y_cm", "must be >= -1000.0"),
    ("decision: {w_self_rad_s: .inf}\n", "decision.w_self_rad_s", "must be finite, got inf"),
    ("camera: {gain: .nan}\n", "camera.gain", "must be finite, got nan"),
    ("serve: {deadman_s: -.inf}\n", "serve.deadman_s", "must be finite, got -inf"),
    ("camera: {pixel_format: XVID}\n", "camera.pixel_format", "must be one of YUYV, UYVY"),
    ("camera: {pixel_format: yuyv}\n", "camera.pixel_format", "got 'yuyv'"),
])
def test_absurd_values_refused_naming_the_key(tmp_path, text, key, needle):
    p = tmp_path / "absurd.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError) as ei:
        config.load(p)
    assert ei.value.key == key and needle in str(ei.value), str(ei.value)


@pytest.mark.parametrize("text", ["", "# only a comment\n", "\n\n"])
def test_an_empty_config_is_the_defaults(tmp_path, text):
    p = tmp_path / "empty.yaml"
    p.write_text(text)
    assert config.load(p) == config.Config()


@pytest.mark.parametrize("text,got", [("[1, 2]\n", "list"), ("5\n", "int"), ("just words\n", "str"),
                                       ("- a\n- b\n", "list")])
def test_a_config_that_is_not_a_mapping_names_the_file(tmp_path, text, got):
    p = tmp_path / "notamap.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError) as ei:
        config.load(p)
    assert str(ei.value) == f"config {p}: (top level): expected a mapping, got {got}"


def test_a_config_that_is_not_a_mapping_is_one_line_before_any_work(tmp_path):
    p = tmp_path / "notamap.yaml"
    p.write_text("- a\n- b\n")
    r = cli_here("eval", "--runs", "1", "--config", p, "--out", tmp_path / "o")  # in-process
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr
    assert str(p) in r.stderr and "expected a mapping, got list" in r.stderr, r.stderr
    assert not (tmp_path / "o").exists()


def _limited_memory():
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))  # a runaway read fails here, not the machine


@pytest.mark.parametrize("argv", [["config", "show", "--config", "/dev/zero"],
                                  ["sim", "--camera", "analytic", "--scenario", "/dev/zero"]])
def test_a_config_or_scenario_that_never_ends_is_refused(tmp_path, argv):
    r = subprocess.run([sys.executable, "-m", "vdock.cli", *argv, *(["--out", str(tmp_path / "o")] if argv[0] == "sim"
                                                                      else [])],
                       capture_output=True, text=True, preexec_fn=_limited_memory, timeout=120)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert "/dev/zero: " in r.stderr and "longer than 1 MB" in r.stderr, r.stderr

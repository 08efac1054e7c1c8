"""Issue 12 (part B): bad numbers, configs, scenarios and recordings are refused in one line
(exit 2, or 3 for a device), never a traceback, never a NaN in the output."""

import json

import pytest

from vdock.cli import main


def _run(capsys, *argv):
    """Run the CLI in-process; the exit code and what it printed."""
    try:
        rc = main(list(argv))
    except SystemExit as exc:  # argparse
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


def _refused(capsys, *argv, needle=""):
    rc, out, err = _run(capsys, *argv)
    assert rc == 2, (rc, out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert needle in lines[0], lines[0]
    return lines[0]


# ------------------------------------------------------------------ numbers on the command line
@pytest.mark.parametrize("argv,needle", [
    (["view", "--pose=0,-100,90", "--servo=inf"], "--servo"),
    (["view", "--pose=0,-100,90", "--servo=nan", "--json"], "--servo"),
    (["view", "--pose=nan,-100,90"], "--pose"),
    (["view", "--pose=1e308,-100,90"], "--pose"),
    (["eval", "--runs", "1", "--seed", "-5"], "--seed"),
    (["eval", "--runs", "1", "--kick-max-deg", "1e308"], "--kick-max-deg"),
    (["eval", "--runs", "1", "--noise-px", "nan", "--json"], "--noise-px"),
    (["eval", "--runs", "0"], "--runs"),
    (["eval", "--runs", "1", "--drop", "2"], "--drop"),
    (["run", "--backend", "sim", "--max-time", "-5"], "--max-time"),
    (["run", "--backend", "sim", "--max-time", "nan"], "--max-time"),
    (["replay", "somewhere", "--tolerance", "nan"], "--tolerance"),
    (["sim", "--no-plots", "--live", "127.0.0.1:0", "--live-speed", "nan"], "--live-speed"),
    (["video", "v.mp4", "--live", "127.0.0.1:0", "--live-speed", "nan"], "--live-speed"),
    (["sim", "--no-plots", "--live", "127.0.0.1:0", "--live-speed", "1e308"], "--live-speed"),
    (["serve", "--backend", "sim", "--speed", "nan"], "--speed"),
    (["calibrate", "lset", "--distance-cm", "1e308", "--images", "."], "--distance-cm"),
])
def test_bad_numbers_are_refused_by_argparse(capsys, tmp_path, argv, needle):
    _refused(capsys, *argv, needle=needle)


def test_config_before_the_subcommand(capsys, tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("decision: {l_set_px: 77}\nsim: {t_max_s: 5}\n")
    rc, out, _ = _run(capsys, "--config", str(f), "config", "show")
    assert rc == 0 and "l_set_px: 77.0" in out
    rc, out, _ = _run(capsys, "--config", str(f), "sim", "--camera", "analytic", "--no-plots",
                      "--out", str(tmp_path / "o"))
    assert rc == 12 and "t_max = 5 s" in out  # the file's 5 s limit was used
    _refused(capsys, "--config", str(f), "config", "show", "--config", str(tmp_path / "other.yaml"),
             needle="--config given twice")


# ------------------------------------------------------------------ configs
CAMERA_INFO = ("image_width: {w}\nimage_height: {h}\ncamera_matrix: {{rows: 3, cols: 3, data: [{fx}, 0, 320, 0, {fx}, "
               "240, 0, 0, 1]}}\ndistortion_coefficients: {{rows: 1, cols: 5, data: [0, 0, 0, 0, 0]}}\n")


@pytest.mark.parametrize("text,needle", [
    ("benchmark: {vertex_l_cm: [0, 0]}\n", "benchmark.vertex_l_cm"),
    ("benchmark: {vertex_r_cm: [0, 0.1]}\n", "benchmark.vertex_r_cm"),
    ("benchmark: {vertex_r_cm: [-10, 10]}\n", "benchmark.vertex_r_cm"),  # on the line B-L: not a V
    ("benchmark: {vertex_l_cm: [-50, 50]}\n", "panel_length_cm"),
    ("camera: {width_px: 1, height_px: 1}\n", "camera.width_px"),
    ("camera: {width_px: 40000, height_px: 30000}\n", "camera.width_px"),
    ("camera: {u0_px: 900}\n", "camera.u0_px"),
    ("sim: {dt_s: 0.000001}\n", "sim.dt_s"),
    ("sim: {dt_s: 0.01, t_max_s: 1e5}\n", "sim.t_max_s"),
    ("sim: {substeps: 10000}\n", "sim.substeps"),
    ("decision: {l_set_px: 80}\ndecision: {c1_px: 3}\n", "duplicate key 'decision' at line 2 (first at line 1)"),
    ("decision:\n  l_set_px: 80\n  l_set_px: 81\n", "duplicate key 'l_set_px' at line 3"),
    ("decision: {l_set_px: [1,\n", "not valid YAML at line"),
])
@pytest.mark.parametrize("command", [["view", "--pose=0,-100,90"], ["marker", "--out", "m.svg"],
                                     ["sim", "--camera", "analytic", "--no-plots"]])
def test_bad_configs_are_refused_naming_the_key(capsys, tmp_path, monkeypatch, text, needle, command):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "c.yaml").write_text(text)
    line = _refused(capsys, *command, "--config", "c.yaml", needle=needle)
    assert "c.yaml" in line
    assert not (tmp_path / "m.svg").exists() and not (tmp_path / "runs").exists()


@pytest.mark.parametrize("w,h,fx,needle", [(-5, 480, 600, "image_width"), (640, 0, 600, "image_height"),
                                           (640, 480, 0, "camera_matrix fx"), (640, 480, ".nan", "fx"),
                                           (640.7, 480, 600, "image_width: expected an integer, got 640.7"),
                                           (640, 480, 0.01, "camera_matrix fx: must be at least 28.0 px")])
def test_calibration_file_values_are_checked(capsys, tmp_path, w, h, fx, needle):
    (tmp_path / "ci.yaml").write_text(CAMERA_INFO.format(w=w, h=h, fx=fx))
    (tmp_path / "c.yaml").write_text("camera: {calibration_file: ci.yaml}\n")
    line = _refused(capsys, "config", "show", "--config", str(tmp_path / "c.yaml"), needle=needle)
    assert "camera.calibration_file" in line and "ci.yaml" in line


def test_yaml_1_2_numbers(capsys, tmp_path):
    (tmp_path / "c.yaml").write_text("decision: {l_set_px: 1e2}\nfailure: {total_timeout_s: 2.5E+2}\n")
    from vdock import config
    c = config.load(tmp_path / "c.yaml")
    assert c.decision.l_set_px == 100.0 and c.failure.total_timeout_s == 250.0


def test_a_resolution_without_its_principal_point_centres_it(tmp_path):
    from vdock import config
    (tmp_path / "c.yaml").write_text("camera: {width_px: 1280, height_px: 720}\n")
    c = config.load(tmp_path / "c.yaml").camera
    assert (c.u0_px, c.v0_px) == (640.0, 360.0)
    (tmp_path / "c.yaml").write_text("camera: {width_px: 1280, height_px: 720, u0_px: 630.5}\n")
    c = config.load(tmp_path / "c.yaml").camera
    assert (c.u0_px, c.v0_px) == (630.5, 360.0)  # the given one is kept


def test_dbc_file_is_relative_to_the_config_folder(tmp_path, monkeypatch):
    from vdock import config
    (tmp_path / "robot").mkdir()
    (tmp_path / "robot" / "c.yaml").write_text("base: {protocol: dbc, dbc_file: base.dbc}\n")
    monkeypatch.chdir(tmp_path)
    assert config.load("robot/c.yaml").base.dbc_file == "robot/base.dbc"


def test_write_and_config_share_one_yaml_rule(tmp_path):
    """--write refuses a duplicated key with the same words and line as config loading."""
    from vdock import config
    from vdock.calibration.config_edit import set_keys
    from vdock.errors import VdockError

    f = tmp_path / "c.yaml"
    f.write_text("# robot\ndecision:\n  l_set_px: 80\n  l_set_px: 81\ndetector: {chroma_min: 1e1}\n")
    before = f.read_bytes()
    with pytest.raises(VdockError) as a:
        config.load(f)
    with pytest.raises(VdockError) as b:
        set_keys(f, {"decision.l_set_px": 90.0})
    why = "duplicate key 'l_set_px' at line 4 (first at line 3)"
    assert why in str(a.value) and why in str(b.value)
    assert f.read_bytes() == before
    f.write_text("# robot\ndetector: {chroma_min: 1e1}\n")
    set_keys(f, {"decision.l_set_px": 90.0})
    c = config.load(f)
    assert c.detector.chroma_min == 10.0 and c.decision.l_set_px == 90.0 and f.read_text().startswith("# robot")


# ------------------------------------------------------------------ scenarios and starts
@pytest.mark.parametrize("text,needle", [
    ("start: [.nan, -200, 90]\n", "start[0]"),
    ("start: [100, .inf, 90]\n", "start[1]"),
    ("start: [100, -200, 90]\nevents:\n  - {t_s: 3, rotate_deg: .inf}\n", "events[0].rotate_deg"),
    ("start: [100, -200, 90]\nevents:\n  - {t_s: .nan, rotate_deg: 10}\n", "events[0].t_s"),
    ("start: [100, -200, 90]\nevents:\n  - {t_s: -1, rotate_deg: 10}\n", "events[0].t_s"),
    ("start: [100, -200, 90]\nevents:\n  - {t_s: 3, drag_to: [.nan, 0, 0]}\n", "events[0].drag_to[0]"),
    ("start: [100, -200, 90]\nevents:\n  - {t_s: 3, freeze_camera_s: -2}\n", "freeze_camera_s"),
    ("start: [100, -200, 90]\nstart: [0, -100, 90]\n", "duplicate key 'start' at line 2"),
    ("start: [100, -200, 90]\nevents:\n  - {t_s: 3, drag_to: [100, 50, 0]}\n", "the drag at 3 s"),
    ("start: [0, 200, -90]\n", "inside the mother robot"),
])
def test_bad_scenarios_are_refused(capsys, tmp_path, text, needle):
    (tmp_path / "s.yaml").write_text(text)
    for cmd in (["sim", "--camera", "analytic", "--no-plots"], ["run", "--backend", "sim", "--fast"]):
        _refused(capsys, *cmd, "--scenario", str(tmp_path / "s.yaml"), "--out", str(tmp_path / "o"), needle=needle)


@pytest.mark.parametrize("start,needle", [("--start=0,200,-90", "--start (0, 200, -90) is inside the mother robot,"),
                                          ("--start=100,5,90", "inside the mother robot's hull"),
                                          ("--start=0,0.5,90", "already docked"),
                                          ("--start=0,0.5,-90", "is in the station but not docked")])
def test_starts_inside_the_mother_robot_are_refused(capsys, tmp_path, start, needle):
    _refused(capsys, "sim", "--camera", "analytic", "--no-plots", start, "--out", str(tmp_path), needle=needle)


def test_undock_needs_a_docked_pose_not_one_inside_the_mother(capsys, tmp_path):
    _refused(capsys, "undock", "--start=0,200,90", "--out", str(tmp_path), needle="not docked")
    # in the station but facing away (it backed 81 cm through the station's back) or sideways
    for start in ("--start=0,0.5,-90", "--start=15,5,0", "--start=0,0.5,101"):
        line = _refused(capsys, "undock", start, "--out", str(tmp_path), needle="not docked")
        assert "within 10 deg of 90" in line
    rc, out, _ = _run(capsys, "undock", "--start=0,0.5,90", "--out", str(tmp_path))
    assert rc == 0 and "undocked" in out


def test_json_output_is_strict():
    """NaN and infinities never reach the output as the invalid JSON tokens NaN/Infinity."""
    from vdock.runlog import json_text
    text = json_text({"a": float("nan"), "b": [1.5, float("inf")], "c": {"d": -float("inf")}, "e": "x"})
    assert json.loads(text, parse_constant=lambda c: pytest.fail(c)) == {"a": None, "b": [1.5, None],
                                                                         "c": {"d": None}, "e": "x"}


# ------------------------------------------------------------------ replay of a damaged recording
@pytest.fixture(scope="module")
def recording(near_folder):
    return near_folder  # the recording folder of earlier versions (cycles.csv) made from the shared docking


def _cell(line, i, text):
    cells = line.split(",")
    cells[i] = text
    return ",".join(cells)


def _damaged(src, dst, edit):
    import shutil
    shutil.copytree(src, dst)
    lines = (dst / "cycles.csv").read_text().splitlines(keepends=True)
    (dst / "cycles.csv").write_text(edit(lines))
    return dst


@pytest.mark.parametrize("edit,needle", [
    (lambda ls: ls[0], "no cycles in it"),  # header only
    (lambda ls: "", "no column"),  # zero bytes
    (lambda ls: "".join(ls[:-1]) + ",".join(ls[-1].split(",")[:6]), "B_f missing (truncated?)"),
    (lambda ls: ls[0] + _cell(ls[1], 2, "fast") + "".join(ls[2:]), "line 2: dt_s not a finite number: 'fast'"),
    (lambda ls: ls[0] + _cell(ls[1], 3, "nan") + "".join(ls[2:]), "line 2: servo_deg not a finite number"),
    (lambda ls: ls[0] + ls[1].rstrip("\n") + ",1,2\n" + "".join(ls[2:]), "no differences"),  # extra cells: ignored
    (lambda ls: "".join(ln.split(",", 1)[1] for ln in ls), "no column cycle"),
])
def test_replay_refuses_a_damaged_cycles_log(capsys, tmp_path, recording, edit, needle):
    rec = _damaged(recording, tmp_path / "rec", edit)
    if needle == "no differences":
        rc, out, err = _run(capsys, "replay", str(rec))
        assert rc == 0 and needle in out, err
        return
    _refused(capsys, "replay", str(rec), needle=needle)


def test_replay_of_the_undamaged_recording(capsys, recording, near_replay):
    rc, out, _ = _run(capsys, "replay", str(recording))
    assert rc == 0 and "no differences" in out
    # the MCAP it was made from: its replay is run once for this test and test_video_replay's (conftest)
    assert near_replay.returncode == 0 and "no differences" in near_replay.stdout, near_replay.stderr


# ------------------------------------------------------------------ devices
def _video(path, w, h, n=20):
    import cv2
    import numpy as np
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (w, h))
    for k in range(n):
        out.write(np.full((h, w, 3), (k * 10) % 255, np.uint8))
    out.release()
    return path


def test_hw_check_probes_each_device_on_its_own(capsys, tmp_path):
    (tmp_path / "g.txt").write_text("hello\n")
    _video(tmp_path / "cam.avi", 320, 240)
    (tmp_path / "hw.yaml").write_text(
        "servo: {protocol: dynamixel2, port: /dev/vdock-no-such-port}\n"
        "base: {protocol: dbc, dbc_file: g.txt, interface: virtual, channel: vdock-hw-test}\n"
        f"camera: {{source: {tmp_path / 'cam.avi'}}}\n")
    rc, out, err = _run(capsys, "hw", "check", "--config", str(tmp_path / "hw.yaml"))
    assert rc == 3 and "Traceback" not in err, err
    lines = out.splitlines()
    assert [ln.split()[:2] for ln in lines] == [["servo", "FAIL"], ["base", "FAIL"], ["camera", "FAIL"]], out
    assert "base.dbc_file" in lines[1] and "g.txt: not a DBC file" in lines[1] and str(tmp_path) in lines[1]
    assert "frames are 320x240 but camera.width_px/height_px are 640x480" in lines[2]


@pytest.fixture
def robot(tmp_path):
    """Emulated devices on their real transports: a Dynamixel on a pty and an AgileX on a virtual
    CAN bus; ``robot(w, h, base=...)`` writes a config for them and a camera video of w x h."""
    import uuid

    from vdock.sim.emulators import AgileXEmulator, DynamixelEmulator
    devices = [DynamixelEmulator(1)]

    def make(w=640, h=480, base=True):
        channel = f"bad-input-{uuid.uuid4().hex[:8]}"
        if base:
            devices.append(AgileXEmulator("virtual", channel))
        _video(tmp_path / "cam.avi", w, h, n=200)
        path = tmp_path / "robot.yaml"
        path.write_text(f"servo: {{protocol: dynamixel2, port: {devices[0].port}}}\n"
                        f"base: {{protocol: agilex, interface: virtual, channel: {channel}}}\n"
                        f"camera: {{source: {tmp_path / 'cam.avi'}}}\nruntime: {{on_fault: exit}}\n")
        return str(path)

    yield make
    for d in devices:
        d.close()


def test_run_with_a_silent_base_is_a_device_failure(capsys, tmp_path, robot):
    """No feedback from the base at all: exit 3 at once (README: device failure), not 15 after 10 s."""
    import time
    cfg = robot(base=False)
    t0 = time.monotonic()
    rc, out, err = _run(capsys, "run", "--config", cfg, "--out", str(tmp_path / "o"))
    assert rc == 3 and time.monotonic() - t0 < 5, (rc, err)
    assert err.strip().splitlines()[-1].endswith("no feedback in 0.5 s") and "Traceback" not in err


def test_run_camera_of_another_size_is_refused(capsys, tmp_path, robot):
    """A camera that delivers frames of another size than the config's would steer with wrong intrinsics."""
    rc, out, err = _run(capsys, "run", "--config", robot(320, 240), "--out", str(tmp_path / "o"))
    assert rc == 3 and "frames are 320x240 but camera.width_px/height_px are 640x480" in err, err
    rc, out, err = _run(capsys, "run", "--config", robot(640, 480), "--out", str(tmp_path / "o"),
                        "--max-time", "1")
    assert rc != 3 and "frames are" not in err, err  # the right size starts the loop


def test_hil_with_the_default_config_drives_the_real_drivers(tmp_path):
    """--backend hil with servo and base left at sim: emulated Dynamixel and AgileX, said on stderr."""
    import subprocess
    import sys
    (tmp_path / "near.yaml").write_text("start: [0, -60, 90]\n")
    r = subprocess.run([sys.executable, "-m", "vdock.cli", "run", "--backend", "hil", "--fast", "--scenario",
                        str(tmp_path / "near.yaml"), "--out", str(tmp_path / "o")], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    assert "emulating a Dynamixel" in r.stderr and "emulating an AgileX base" in r.stderr
    assert "servo XL430-W250" in r.stderr and "base base agilex on virtual:" in r.stderr


def test_ctrl_c_says_interrupted(tmp_path):
    import signal
    import subprocess
    import sys
    import time
    from clitools import as_from_a_terminal
    p = subprocess.Popen([sys.executable, "-m", "vdock.cli", "run", "--backend", "sim", "--out", str(tmp_path)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=as_from_a_terminal)
    t_end = time.monotonic() + 120
    log = tmp_path / "log.csv.partial"  # log.csv when the run is done
    while time.monotonic() < t_end and not (log.exists() and log.read_text().count("\n") > 5):
        time.sleep(0.1)  # the loop runs (and has its signal handlers)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=30)
    assert p.returncode == 130 and "Traceback" not in err, err
    assert out.startswith("interrupted (SIGINT/SIGTERM): base stopped, not docked") and "None" not in out, out


# ------------------------------------------------------------------ images and videos
def _rendered_jpeg(path, cfg=None):
    import cv2

    from vdock.config import Config
    from vdock.sim.renderer import Renderer
    import math
    img = Renderer(cfg or Config()).render(0.0, -60.0, math.radians(90.0), 0.0)
    assert cv2.imwrite(str(path), img)
    return path


def test_detect_rejects_a_truncated_jpeg_and_png(capsys, tmp_path):
    whole = _rendered_jpeg(tmp_path / "whole.jpg")
    data = whole.read_bytes()
    (tmp_path / "cut.jpg").write_bytes(data[: len(data) * 2 // 3])
    png = _rendered_jpeg(tmp_path / "whole.png")
    (tmp_path / "cut.png").write_bytes(png.read_bytes()[:-30])
    rc, out, err = _run(capsys, "detect", str(whole), str(tmp_path / "cut.jpg"), str(png), str(tmp_path / "cut.png"))
    assert rc == 2 and "Traceback" not in err
    assert [json.loads(ln)["image"] for ln in out.splitlines()] == [str(whole), str(png)]
    assert err.count("not a readable image (or cut short)") == 2 and "cut.jpg" in err and "cut.png" in err


def test_frames_of_another_size_than_the_config_warn_once(capsys, tmp_path):
    import cv2
    _rendered_jpeg(tmp_path / "a.png")
    img = cv2.imread(str(tmp_path / "a.png"))
    for name in ("b.png", "c.png"):
        cv2.imwrite(str(tmp_path / name), cv2.resize(img, (320, 240)))
    rc, out, err = _run(capsys, "detect", str(tmp_path))
    assert rc == 0 and len(out.splitlines()) == 3
    assert err.count("warning") == 1 and "frames are 320x240 but camera.width_px/height_px are 640x480" in err
    _video(tmp_path / "v.avi", 320, 240, n=5)
    rc, out, err = _run(capsys, "video", str(tmp_path / "v.avi"))
    assert rc == 0 and err.count("warning") == 1 and "frames are 320x240" in err


def test_sim_log_is_on_disk_while_it_runs(tmp_path):
    """runlog.py's promise: each row flushed, so a run that is stopped keeps what it logged."""
    import signal
    import subprocess
    import sys
    import time
    from clitools import as_from_a_terminal
    p = subprocess.Popen([sys.executable, "-m", "vdock.cli", "sim", "--no-plots", "--out", str(tmp_path)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=as_from_a_terminal)
    log, rows = tmp_path / "log.csv.partial", 0  # log.csv when the run is done
    t_end = time.monotonic() + 120
    while time.monotonic() < t_end and p.poll() is None and rows < 30:
        rows = log.read_text().count("\n") if log.exists() else 0
        time.sleep(0.05)
    assert p.poll() is None and rows >= 30  # rows on disk long before the run ends
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 130 and "Traceback" not in err, (p.returncode, err)
    assert err.strip() == f"vdock sim: interrupted; the log so far is in {log}", err
    assert log.read_text().count("\n") >= rows and not (tmp_path / "log.csv").exists()


def test_run_gives_the_signal_handlers_back(capsys, tmp_path):
    """In-process `vdock run` used to leave its SIGTERM handler behind: a multiprocessing pool
    forked later could not terminate its workers (test_eval hung in Pool.terminate)."""
    import signal
    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    (tmp_path / "near.yaml").write_text("start: [0, -60, 90]\n")
    rc, out, err = _run(capsys, "run", "--backend", "sim", "--fast", "--scenario", str(tmp_path / "near.yaml"),
                        "--max-time", "0.3", "--out", str(tmp_path / "o"))
    assert rc == 12, err
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before


# ------------------------------------------------------------------ a hostile tester's second round
def test_the_widest_lens_allowed_renders(capsys, tmp_path):
    """The least focal length a 640 px camera can have (a 170 deg view) renders: the background
    strip (2 pi k_x wide, narrower than the frame) is seen round more than once, not cut short."""
    import warnings
    (tmp_path / "c.yaml").write_text("camera: {kx_px: 28, ky_px: 28}\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # numpy's overflow or division by zero: a failure
        rc, out, err = _run(capsys, "view", "--pose=0,-100,90", "--render", str(tmp_path / "v.png"),
                            "--config", str(tmp_path / "c.yaml"))
    assert rc == 0 and "Traceback" not in err, err
    import cv2
    assert cv2.imread(str(tmp_path / "v.png")).shape == (480, 640, 3)
    _refused(capsys, "sweep", "--set", "camera.kx_px=0.001", "--camera", "rendered", "--runs", "1",
             "--out", str(tmp_path / "s"), needle="camera.kx_px: must be at least 28.0 px")
    assert not (tmp_path / "s").exists()


@pytest.mark.parametrize("argv", [["calibrate", "lset", "--distance-cm", "60"], ["calibrate", "intrinsics",
                                                                                  "--out", "c.yaml"]])
def test_a_camera_index_too_big_for_opencv(capsys, tmp_path, monkeypatch, argv):
    monkeypatch.chdir(tmp_path)
    _refused(capsys, *argv, "--camera", "99999999999999999999",
             needle="camera 99999999999999999999: cannot open: a device index is 0-10000")
    _refused(capsys, *argv, "--camera", "\u00b2", needle="camera \u00b2: cannot open")  # a digit to str.isdigit


def test_hw_check_of_a_camera_index_too_big(capsys, tmp_path):
    (tmp_path / "hw.yaml").write_text('camera: {source: "99999999999999999999"}\n')
    rc, out, err = _run(capsys, "hw", "check", "--config", str(tmp_path / "hw.yaml"))
    assert rc == 3 and "Traceback" not in err, err
    assert "camera FAIL camera 99999999999999999999: cannot open" in out, out


def test_detect_refuses_what_is_no_image_file_before_reading_it(tmp_path):
    """/dev/zero, a 20 GB sparse file and a FIFO: refused at once (they were read until memory ran out)."""
    import os
    import subprocess
    import sys
    import time
    sparse = tmp_path / "sparse.png"
    with open(sparse, "wb") as fh:
        fh.truncate(20 << 30)
    os.mkfifo(tmp_path / "fifo.png")
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "vdock.cli", "detect", "/dev/zero", str(sparse),
                        str(tmp_path / "fifo.png")], capture_output=True, text=True, timeout=60, preexec_fn=_limited_memory)
    assert r.returncode == 2 and "Traceback" not in r.stderr and r.stdout == "", r.stderr[-2000:]
    assert r.stderr.splitlines() == ["vdock detect: /dev/zero: not a regular file or a pipe",
                                     f"vdock detect: {sparse}: 20480 MB, larger than an image can be (128 MB)",
                                     f"vdock detect: {tmp_path / 'fifo.png'}: not a readable image (or cut short)"], \
        r.stderr  # (a FIFO with no writer: nothing came through it)
    assert time.monotonic() - t0 < 30


def test_detect_reads_an_image_through_a_pipe(tmp_path):
    """`cat img.png | vdock detect /dev/stdin`: a pipe is read (up to the size cap), as before the cap."""
    import subprocess
    import sys
    from pathlib import Path
    img = Path(__file__).parent / "data" / "s1_beside_blue_clutter.png"
    with open(img, "rb") as fh:
        r = subprocess.run([sys.executable, "-m", "vdock.cli", "detect", "/dev/stdin"], stdin=fh,
                           capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and '"B_f": true' in r.stdout, r.stderr[-2000:]


def _limited_memory():
    import resource
    resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))  # a runaway read fails here, not the machine


@pytest.mark.parametrize("argv,needle", [
    (["view", "--pose=0,-100,90", "--render", ""], "--render: empty path"),
    (["detect", ""], "argument PATH: empty path"),
    (["detect", "x.png", "--annotate", ""], "argument --annotate: empty path"),
    (["detect", "x.png", "--masks", ""], "argument --masks: empty path"),
    (["sim", "--camera", "analytic", "--no-plots", "--out", ""], "--out: empty path"),
    (["sim", "--no-plots", "--out", "s", "--record", ""], "argument --record: empty path"),
    (["sim", "--no-plots", "--out", "s", "--video", ""], "--video: empty path"),
    (["sim", "--no-plots", "--out", "s", "--live", ""], "argument --live: empty address"),
    (["sim", "--no-plots", "--out", "s", "--scenario", ""], "scenario: empty name"),
    (["video", "x.mp4", "--csv", ""], "argument --csv: empty path"),
    (["video", "x.mp4", "--out", ""], "argument --out: empty path"),
    (["video", ""], "argument IN: empty path"),
    (["serve", "--backend", "sim", "--bind", ""], "argument --bind: empty address"),
    (["eval", "--runs", "1", "--out", ""], "argument --out: empty path"),
    (["sweep", "--set", "decision.l_set_px=80", "--runs", "1", "--out", ""], "argument --out: empty path"),
    (["undock", "--out", ""], "argument --out: empty path"),
    (["run", "--backend", "sim", "--out", ""], "argument --out: empty path"),
    (["marker", "--out", ""], "argument --out: empty path"),
    (["replay", ""], "empty path"),
    (["calibrate", "lset", "--distance-cm", "40", "--images", ""], "argument --images: empty path"),
    (["config", "show", "--config", ""], "(file): empty path"),
])
def test_an_empty_path_is_refused_not_taken_as_the_current_folder(capsys, tmp_path, monkeypatch, argv, needle):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "x.png").write_bytes(b"")
    (tmp_path / "x.mp4").write_bytes(b"")
    _refused(capsys, *argv, needle=needle)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.mp4", "x.png"]  # nothing written here


CAMERA_INFO_8 = ("image_width: 640\nimage_height: 480\ncamera_matrix: {{rows: 3, cols: 3, data: [600, 0, 320, 0, 600, "
                 "240, 0, 0, 1]}}\ndistortion_model: {model}\ndistortion_coefficients: {{rows: 1, cols: {n}, "
                 "data: {data}}}\n")


@pytest.mark.parametrize("model,data,needle", [
    ("rational_polynomial", [0.1, 0.01, 0, 0, 0.001, 0.5, 0.2, 0.1], "distortion_coefficients: 8 given, 3 beyond"),
    ("plumb_bob", [0.1, 0.01, 0, 0, 0.001, 0.0, 0.0, 1e-3], "distortion_coefficients: 8 given"),
    ("equidistant", [0.1, 0.01, 0, 0], "distortion_model: 'equidistant' is not supported"),
    ("[1, 2]", [0.1, 0.01, 0, 0, 0], "distortion_model: expected a string, got list"),
])
def test_a_lens_model_vdock_has_not_is_refused(capsys, tmp_path, model, data, needle):
    """Coefficients beyond plumb-bob's five were cut off without a word: another lens than the file's."""
    (tmp_path / "ci.yaml").write_text(CAMERA_INFO_8.format(model=model, n=len(data), data=data))
    (tmp_path / "c.yaml").write_text("camera: {calibration_file: ci.yaml}\n")
    line = _refused(capsys, "config", "show", "--config", str(tmp_path / "c.yaml"), needle=needle)
    assert "camera.calibration_file" in line and "ci.yaml" in line and str(tmp_path / "c.yaml") in line


def test_a_rational_polynomial_lens_with_k4_to_k6_zero_is_plumb_bob(capsys, tmp_path):
    (tmp_path / "ci.yaml").write_text(CAMERA_INFO_8.format(model="rational_polynomial", n=8,
                                                           data=[0.1, 0.01, 0, 0, 0.001, 0, 0, 0]))
    (tmp_path / "c.yaml").write_text("camera: {calibration_file: ci.yaml}\n")
    rc, out, err = _run(capsys, "config", "show", "--config", str(tmp_path / "c.yaml"))
    assert rc == 0 and "distortion: [0.1, 0.01, 0.0, 0.0, 0.001]" in out and "kx_px: 600.0" in out, err


@pytest.mark.parametrize("value,needle", [("/nonexist", "/nonexist: no such file"), ("../v.png", "no such file"),
                                          ("v.png", "v.png: cannot read"), ("ci.yaml", "distortion_coefficients")])
def test_sweep_reads_a_calibration_file_as_a_config_does(capsys, tmp_path, monkeypatch, value, needle):
    """--set camera.calibration_file=F was taken without reading F: ranked as the default intrinsics."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "v.png").write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe\x00")
    (tmp_path / "ci.yaml").write_text(CAMERA_INFO_8.format(model="rational_polynomial", n=8,
                                                           data=[0, 0, 0, 0, 0, 0.5, 0, 0]))
    line = _refused(capsys, "sweep", "--set", f"camera.calibration_file={value}", "--runs", "1", "--out", "sz",
                    needle=needle)
    assert "camera.calibration_file" in line and "--set" in line
    assert not (tmp_path / "sz").exists()


def test_sweep_applies_a_calibration_file_relative_to_the_current_folder(tmp_path, monkeypatch):
    from vdock.config import Config
    from vdock.sweep import build_points
    monkeypatch.chdir(tmp_path)
    (tmp_path / "ci.yaml").write_text(CAMERA_INFO.format(w=640, h=480, fx=600))
    keys, points = build_points(Config(), ["camera.calibration_file=ci.yaml,null", "base.dbc_file=robot.dbc"])
    assert [(p.cfg.camera.kx_px, p.cfg.camera.calibration_file) for p in points] == [(600.0, "ci.yaml"),
                                                                                     (692.8, None)]
    assert points[0].cfg.base.dbc_file == "robot.dbc"


ALIAS_BOMB = "".join(f"  {c}: &{c} [" + ",".join([f"*{p}"] * 9) + "]\n" for p, c in zip("abcdefg", "bcdefgh"))
ALIAS_BOMB = '  a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]\n' + ALIAS_BOMB  # 9^8 leaves


@pytest.mark.parametrize("text,needle", [
    ("start: [300, -230, -90]\nname:\n" + ALIAS_BOMB, "name: expected a string, got a mapping"),
    ("start: [300, -230, -90]\nname: [a, b]\n", "name: expected a string, got a list"),
    ("start: [300, -230, -90]\nevents:\n  - {t_s: 3, fault: {a: 1}}\n", "events[0].fault: expected a string"),
    ("start:\n" + ALIAS_BOMB, "start: expected [x_cm, y_cm, heading_deg], got {'a': ['lol'"),
    ("start: [300, -230, -90]\nservo_deg:\n" + ALIAS_BOMB, "servo_deg: expected a number"),
])
def test_a_scenario_field_of_the_wrong_type_is_refused_in_a_short_line(capsys, tmp_path, text, needle):
    """A 1 kB scenario whose name was an alias bomb: 840 MB, and a 254 MB summary.json."""
    (tmp_path / "s.yaml").write_text(text)
    line = _refused(capsys, "sim", "--camera", "analytic", "--no-plots", "--scenario", str(tmp_path / "s.yaml"),
                    "--out", str(tmp_path / "o"), needle=needle)
    assert len(line) < 500 and not (tmp_path / "o").exists()


def test_a_config_value_of_the_wrong_type_is_shown_short(capsys, tmp_path):
    (tmp_path / "c.yaml").write_text("decision:\n  l_set_px:\n" + ALIAS_BOMB.replace("  ", "    "))
    line = _refused(capsys, "config", "show", "--config", str(tmp_path / "c.yaml"),
                    needle="decision.l_set_px: expected a number, got {'a': ['lol'")
    assert len(line) < 500


def test_a_scenario_name_that_is_a_number_is_its_text(capsys, tmp_path):
    (tmp_path / "s.yaml").write_text("start: [0, -60, 90]\nname: 42\n")
    rc, out, err = _run(capsys, "sim", "--camera", "analytic", "--no-plots", "--scenario", str(tmp_path / "s.yaml"),
                        "--out", str(tmp_path / "o"))
    assert rc == 0, err
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["scenario"] == "42"

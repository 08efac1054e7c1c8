"""The real-time loop with the real drivers against emulated devices (hardware in the loop)."""

import json
import math
import signal
import subprocess
import sys
import threading
import time
import uuid

import pytest

from vdock.cli import main
from vdock.drivers.base.can_base import AgileXBase
from vdock.drivers.servo.dynamixel2 import Dynamixel2Servo
from vdock.runlog import read_rows
from vdock.runtime import RealClock, RuntimeLoop
from vdock.sim.emulators import AgileXEmulator, DynamixelEmulator
from vdock.sim.renderer import Renderer
from vdock.sim.rendered_source import VideoOut
from vdock.sim.scenario import Scenario
from vdock.sim.world import SimCamera, World


class Rig:
    """World + emulated servo and base + the real drivers + the rendered camera."""

    def __init__(self, cfg, tmp_path, start=(0.0, -150.0, 90.0)):
        self.world = World(cfg, Scenario("t", start))
        self.dxl = DynamixelEmulator(1, self.world)
        ch = f"rt-{uuid.uuid4().hex[:6]}"
        self.agx = AgileXEmulator("virtual", ch, self.world)
        cfg.servo.protocol, cfg.servo.port = "dynamixel2", self.dxl.port
        cfg.base.protocol, cfg.base.interface, cfg.base.channel = "agilex", "virtual", ch
        cfg.runtime.rate_hz = 20.0
        self.cam = SimCamera(self.world)
        self.servo = Dynamixel2Servo(cfg.servo)
        self.base = AgileXBase(cfg.base)
        self.log = tmp_path / "log.csv"
        self.loop = RuntimeLoop(cfg, self.cam, self.servo, self.base, RealClock(), self.log, self.world.advance)

    def close(self):
        for d in (self.servo, self.base, self.dxl, self.agx):
            d.close()


def _zero_after(agx, t_inject):
    for t, v, w in agx.commands:
        if t >= t_inject and v == 0 and w == 0:
            return t - t_inject
    return None


FAULTS = {
    "servo stops answering": lambda r: setattr(r.dxl, "silent", True),
    "servo garbled": lambda r: setattr(r.dxl, "garble", True),
    "servo bad CRC": lambda r: setattr(r.dxl, "bad_crc", True),
    "serial port vanishes": lambda r: r.dxl.vanish(),
    "base feedback stops": lambda r: setattr(r.agx, "silent", True),
    "base e-stop": lambda r: setattr(r.agx, "estop", True),
    "camera freezes": lambda r: setattr(r.cam, "frozen", True),
    "camera ends": lambda r: setattr(r.cam, "ended", True),
}
CAUSE = {"servo": "servo", "serial": "servo", "base feedback": "feedback silent", "base e-stop": "e-stop",
         "camera freezes": "no fresh frame", "camera ends": "stream ended"}


@pytest.mark.parametrize("name", list(FAULTS))
def test_fault_stops_the_base_within_200ms(cfg, tmp_path, name):
    cfg.runtime.on_fault = "exit"
    rig = Rig(cfg, tmp_path)
    inject = {}

    def fire():
        inject["t"] = time.monotonic()
        FAULTS[name](rig)

    timer = threading.Timer(1.5, fire)
    timer.start()
    try:
        rep = rig.loop.run(max_time_s=6.0)
    finally:
        timer.cancel()
        rig.close()
    moving = [v for t, v, w in rig.agx.commands if t < inject["t"] and abs(v) > 0.01]
    assert moving, "the robot was not moving before the fault"
    dt = _zero_after(rig.agx, inject["t"])
    assert dt is not None and dt <= 0.2, f"zero command {dt} s after the fault"
    assert rep.reason == "driver_fault" and rep.exit_code == 15
    key = next(k for k in CAUSE if name.startswith(k))
    assert CAUSE[key] in rep.detail, rep.detail
    rows = read_rows(rig.log)
    assert len(rows) >= 20 and rows[-1]["fault"] and all(r["t_s"] is not None for r in rows)
    assert any(r["state"] == "Adistance" for r in rows)  # the log before the fault is intact


def test_resumes_when_healthy(cfg, tmp_path):
    cfg.runtime.on_fault = "wait"
    rig = Rig(cfg, tmp_path)
    marks = {}

    def freeze():
        marks["freeze"] = time.monotonic()
        rig.cam.frozen = True

    def thaw():
        marks["thaw"] = time.monotonic()
        rig.cam.frozen = False

    def stop():
        rig.loop.stop_event.set()

    timers = [threading.Timer(1.5, freeze), threading.Timer(2.5, thaw), threading.Timer(4.0, stop)]
    for t in timers:
        t.start()
    try:
        rep = rig.loop.run(max_time_s=8.0)
    finally:
        for t in timers:
            t.cancel()
        rig.close()
    assert rep.interrupted and len(rep.faults) == 1
    during = [v for t, v, w in rig.agx.commands if marks["freeze"] + 0.2 < t < marks["thaw"]]
    assert during and all(v == 0 for v in during)
    after = [v for t, v, w in rig.agx.commands if t > marks["thaw"] + cfg.runtime.resume_after_s + 0.1]
    assert any(abs(v) > 0.01 for v in after)  # moving again


def _hil_yaml(tmp_path, servo="dynamixel2"):
    p = tmp_path / "hil.yaml"
    p.write_text(f"servo: {{protocol: {servo}}}\nbase: {{protocol: agilex}}\n")
    return p


def test_vdock_run_hil_docks(tmp_path):
    rc = main(["run", "--backend", "hil", "--fast", "--config", str(_hil_yaml(tmp_path)), "--out", str(tmp_path)])
    s = json.loads((tmp_path / "summary.json").read_text())
    assert rc == 0 and s["docked"] and s["faults"] == []
    assert [x["state"] for x in s["states"]][:3] == ["Blind", "Aiming", "Adistance"]
    rows = read_rows(tmp_path / "log.csv")
    assert len(rows) == s["cycles"] or len(rows) >= s["cycles"] - 1


def test_vdock_run_hil_maestro_and_sim_backend(tmp_path):
    sc = tmp_path / "near.yaml"
    sc.write_text("start: [0, -120, 90]\n")
    assert main(["run", "--backend", "hil", "--fast", "--scenario", str(sc), "--config",
                 str(_hil_yaml(tmp_path, "maestro")), "--out", str(tmp_path / "m")]) == 0
    assert main(["run", "--backend", "sim", "--fast", "--scenario", str(sc), "--out", str(tmp_path / "s")]) == 0


def test_hw_check(cfg, tmp_path, capsys):
    dxl = DynamixelEmulator(1)
    ch = f"hw-{uuid.uuid4().hex[:6]}"
    agx = AgileXEmulator("virtual", ch)
    vid = tmp_path / "cam.avi"
    out = VideoOut(vid, (640, 480), 30)
    r = Renderer(cfg)
    for k in range(60):
        out.write(r.render(0, -100 + k, math.pi / 2, 0))
    out.close()
    conf = tmp_path / "hw.yaml"
    conf.write_text(f"servo: {{protocol: dynamixel2, port: '{dxl.port}'}}\n"
                    f"base: {{protocol: agilex, interface: virtual, channel: {ch}}}\n"
                    f"camera: {{source: '{vid}'}}\n")
    try:
        rc = main(["hw", "check", "--config", str(conf)])
        text = capsys.readouterr().out
        assert rc == 0, text
        lines = text.strip().splitlines()
        assert len(lines) == 3 and all(" OK " in ln for ln in lines)
        assert "XL430-W250" in lines[0] and "msg/s" in lines[1] and "640x480" in lines[2]
        conf.write_text(conf.read_text().replace(dxl.port, "/dev/nonexistent-servo"))
        rc = main(["hw", "check", "--config", str(conf)])
        text = capsys.readouterr().out
        assert rc == 3 and "servo  FAIL" in text and "nonexistent-servo" in text and "base   OK" in text
    finally:
        dxl.close()
        agx.close()


def test_sigint_stops_the_base_and_keeps_the_log(tmp_path):
    p = subprocess.Popen([sys.executable, "-m", "vdock.cli", "run", "--backend", "hil", "--config",
                          str(_hil_yaml(tmp_path)), "--out", str(tmp_path)], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    t_end = time.monotonic() + 120
    while time.monotonic() < t_end and not ((tmp_path / "log.csv").exists()
                                            and (tmp_path / "log.csv").read_text().count("\n") > 10):
        time.sleep(0.1)  # the loop runs (a fixed sleep raced the start-up on a loaded machine)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=20)
    assert p.returncode == 130, err
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["interrupted"] is True and not s["docked"]
    rows = read_rows(tmp_path / "log.csv")
    assert len(rows) >= 10 and "Traceback" not in err


def test_hardware_backend_with_missing_devices_is_one_line(tmp_path):
    conf = tmp_path / "c.yaml"
    conf.write_text("servo: {protocol: dynamixel2, port: /dev/nonexistent}\n")
    r = subprocess.run([sys.executable, "-m", "vdock.cli", "run", "--config", str(conf), "--out", str(tmp_path)],
                       capture_output=True, text=True)
    assert r.returncode == 3 and r.stderr.count("\n") == 1 and "/dev/nonexistent" in r.stderr

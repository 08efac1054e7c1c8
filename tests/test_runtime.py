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
    "base fault bit": lambda r: r.agx.raise_error(0x0100),
    "base RC priority": lambda r: setattr(r.agx, "rc_on", True),
    "base standby": lambda r: (setattr(r.agx, "accept_mode_set", False), setattr(r.agx, "mode", 0)),
    "camera freezes": lambda r: setattr(r.cam, "frozen", True),
    "camera ends": lambda r: setattr(r.cam, "ended", True),
    "camera turns grey": lambda r: (setattr(r.cam, "error", "frames are 480x640, not colour"),
                                    setattr(r.cam, "ended", True)),  # as OpenCVCamera reports it
}
CAUSE = {"servo": "servo", "serial": "servo", "base feedback": "feedback silent", "base e-stop": "e-stop",
         "base fault bit": "base: fault exception; under-voltage fault", "base RC": "RC has priority",
         "base standby": "standby (control mode 0",
         "camera freezes": "no fresh frame", "camera ends": "stream ended",
         "camera turns grey": "camera: frames are 480x640, not colour"}


@pytest.mark.parametrize("name", list(FAULTS))
def test_fault_stops_the_base_within_200ms(cfg, tmp_path, name):
    cfg.runtime.on_fault = "exit"
    if not name.startswith(("servo", "serial")):
        # the emulated servo answers from a thread of this process: under load it missed 3 x 30 ms
        # (3 of 143 loaded runs), a servo fault that ended the run before this one was injected
        cfg.servo.timeout_s = 0.1
    rig = Rig(cfg, tmp_path)
    inject, seen, ready, over = {}, {"rows": 0, "Adistance": False}, threading.Event(), threading.Event()

    def watch(row, frame, det):  # the loop's cycles: the robot drives in Adistance, 20 rows logged
        seen["rows"] += 1
        seen["Adistance"] |= row["state"] == "Adistance"
        if seen["rows"] >= 20 and seen["Adistance"] and abs(rig.agx.v) > 0.01:
            ready.set()

    def fire():  # from another thread, as soon as that holds (it took a fixed 1.5 s wait before)
        if ready.wait(5.0) and not over.is_set():
            inject["t"] = time.monotonic()
            FAULTS[name](rig)

    rig.loop.on_cycle = watch
    timer = threading.Thread(target=fire)
    timer.start()
    try:
        rep = rig.loop.run(max_time_s=6.0)
    finally:
        over.set()
        ready.set()
        timer.join()
        rig.close()
    assert "t" in inject, f"no fault injected: {seen}, {rep.faults}"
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


def test_stalled_loop_stops_the_base(cfg, tmp_path):
    """The loop hangs after a send() (the process alive): the driver's deadline zeroes the base."""
    rig = Rig(cfg, tmp_path)
    hang = {}

    def tick(dt):
        rig.world.advance(dt)
        if "t" not in hang and abs(rig.agx.v) > 0.01 and time.monotonic() - rig.t_start > 1.5:
            hang["t"] = time.monotonic()
            time.sleep(1.2)  # stalled inside the loop, after this cycle's send()
            hang["v_at_end"] = rig.agx.v
            rig.loop.stop_event.set()

    rig.t_start = time.monotonic()
    rig.loop.tick = tick
    try:
        rig.loop.run(max_time_s=8.0)
    finally:
        rig.close()
    assert "t" in hang, "the robot never moved"
    dt = rig.agx.stopped_at - hang["t"]
    assert hang["v_at_end"] == 0.0 and dt < 0.5 and rig.agx.stop_cause == "zero command", dt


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
    out = tmp_path / "o"  # tmp_path holds the config: a run folder must be empty
    rc = main(["run", "--backend", "hil", "--fast", "--config", str(_hil_yaml(tmp_path)), "--out", str(out)])
    s = json.loads((out / "summary.json").read_text())
    assert rc == 0 and s["docked"] and s["faults"] == []
    assert [x["state"] for x in s["states"]][:3] == ["Blind", "Aiming", "Adistance"]
    rows = read_rows(out / "log.csv")
    assert len(rows) == s["cycles"] or len(rows) >= s["cycles"] - 1


def test_hil_docking_goes_on_with_a_low_battery_warning(cfg, tmp_path):
    """--backend hil as `vdock run` builds it, the base warning from the start: docks, the warning logged."""
    from vdock.commands.run_cmd import open_devices, start_emulators
    from vdock.runtime import SteppedClock

    cfg.servo.protocol, cfg.base.protocol, cfg.camera.source = "dynamixel2", "agilex", "sim"
    cfg.servo.timeout_s = 0.5  # stepped time: a servo emulator starved by a loaded machine is no fault here
    world = World(cfg, Scenario("near", (0.0, -120.0, 90.0)))
    emus = start_emulators(cfg, world)
    agx = next(e for e in emus if isinstance(e, AgileXEmulator))
    agx.raise_error(0x0200 | 0x0400)  # under-voltage warning, RC link lost
    camera, servo, base = open_devices(cfg, world)
    loop = RuntimeLoop(cfg, camera, servo, base, SteppedClock(), tmp_path / "log.csv", world.advance)
    try:
        rep = loop.run(max_time_s=200.0)
    finally:
        for d in (camera, servo, base, *emus):
            d.close()
    assert rep.docked and rep.faults == [], rep.detail
    assert rep.warnings and rep.warnings[0][1] == "base: under-voltage warning; RC link lost"
    rows = read_rows(tmp_path / "log.csv")
    assert rows[-1]["warning"] == "under-voltage warning; RC link lost"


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


@pytest.mark.parametrize("inject,line", [
    (lambda a: setattr(a, "rc_on", True), "base   FAIL base agilex on virtual:{ch}: fault RC has priority (control mode 3"),
    (lambda a: (setattr(a, "accept_mode_set", False)), "base   FAIL base agilex on virtual:{ch}: fault standby (control mode 0"),
    (lambda a: a.raise_error(0x0100), "base   FAIL base agilex on virtual:{ch}: fault exception; under-voltage fault"),
    (lambda a: a.raise_error(0x0200), "base   OK   base agilex on virtual:{ch}: normal; warning under-voltage warning"),
])
def test_hw_check_names_base_faults_and_warnings(cfg, tmp_path, capsys, inject, line):
    dxl = DynamixelEmulator(1)
    dxl.trip(1 << 2)  # overheating: in alarm, rebooted because the config allows it
    ch = f"hw-{uuid.uuid4().hex[:6]}"
    agx = AgileXEmulator("virtual", ch)
    inject(agx)
    vid = tmp_path / "cam.avi"
    out = VideoOut(vid, (640, 480), 30)
    r = Renderer(cfg)
    for k in range(30):
        out.write(r.render(0, -100 + k, math.pi / 2, 0))
    out.close()
    conf = tmp_path / "hw.yaml"
    conf.write_text(f"servo: {{protocol: dynamixel2, port: '{dxl.port}', reboot_on_error: true}}\n"
                    f"base: {{protocol: agilex, interface: virtual, channel: {ch}}}\n"
                    f"camera: {{source: '{vid}', exposure: 120, gain: 4, lock_auto: true}}\n")
    try:
        rc = main(["hw", "check", "--config", str(conf)])
    finally:
        dxl.close()
        agx.close()
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[1].startswith(line.format(ch=ch)), lines[1]
    assert rc == (0 if " OK " in line else 3)
    assert lines[0].startswith("servo  OK   XL430-W250") and "rebooted out of alarm (overheating)" in lines[0]
    # a video file takes no capture properties: every lock is reported as ignored
    assert lines[2].startswith("camera OK") and ("auto exposure off ignored, exposure 120 ignored, gain 4 ignored, "
                                                 "white balance lock ignored") in lines[2]


def test_sigint_stops_the_base_and_keeps_the_log(tmp_path):
    p = subprocess.Popen([sys.executable, "-m", "vdock.cli", "run", "--backend", "hil", "--config",
                          str(_hil_yaml(tmp_path)), "--out", str(tmp_path / "o")], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    log = tmp_path / "o" / "log.csv.partial"  # the log while the run goes on; log.csv when it is done
    t_end = time.monotonic() + 120  # start-up (imports, devices) is slow on a loaded machine
    while time.monotonic() < t_end and not (log.exists() and log.read_text().count("\n") >= 12):
        time.sleep(0.1)  # the loop runs (a fixed sleep raced the start-up on a loaded machine)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=20)
    assert p.returncode == 130, err
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["interrupted"] is True and not s["docked"]
    rows = read_rows(tmp_path / "o" / "log.csv")
    assert len(rows) >= 10 and "Traceback" not in err and not log.exists()


def test_a_signal_while_the_loop_holds_the_bases_lock_still_stops_it(tmp_path):
    """SIGTERM landing while the loop's CAN send holds the command sender's lock (widened here
    to 20 ms a send): the handler stopped the base itself, on the main thread, and waited on that
    lock forever; the process ended only by kill -9.  Now the stop goes out from its own thread:
    exit 130 within seconds, the log whole."""
    from clitools import ROOT

    code = ("import sys, time\n"
            "from vdock.drivers.base import command_sender as cs\n"
            "def update(self, msg):\n"
            "    with self._lock:\n"
            "        self._msg, self._last_update, self.expired_at = msg, time.monotonic(), None\n"
            "        time.sleep(0.02)\n"
            "        self.bus.send(msg)\n"
            "cs.CommandSender.update = update\n"
            "from vdock.cli import main\n"
            f"sys.argv = ['vdock', 'run', '--backend', 'hil', '--fast', '--config', {str(_hil_yaml(tmp_path))!r}, "
            f"'--out', {str(tmp_path / 'o')!r}]\n"
            "sys.exit(main())\n")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env={**__import__("os").environ, "PYTHONPATH": str(ROOT)})
    log = tmp_path / "o" / "log.csv.partial"
    t_end = time.monotonic() + 120
    while time.monotonic() < t_end and not (log.exists() and log.read_text().count("\n") >= 12):
        time.sleep(0.1)
    for _ in range(3):  # (a few, at random points of the cycle: one of them lands in a send)
        p.send_signal(signal.SIGTERM)
        time.sleep(0.013)
    try:
        out, err = p.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        p.kill()
        pytest.fail("still running 30 s after SIGTERM (the handler waits on the base's lock)")
    assert p.returncode == 130 and "Traceback" not in err, err
    assert read_rows(tmp_path / "o" / "log.csv")


def test_hardware_backend_with_missing_devices_is_one_line(tmp_path):
    conf = tmp_path / "c.yaml"
    conf.write_text("servo: {protocol: dynamixel2, port: /dev/nonexistent}\n")
    r = subprocess.run([sys.executable, "-m", "vdock.cli", "run", "--config", str(conf), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True)
    assert r.returncode == 3 and r.stderr.count("\n") == 1 and "/dev/nonexistent" in r.stderr


def test_settle_heap_takes_the_startup_heap_out_of_the_collectors_walks():
    """What is alive when the loop starts is never walked again by a collection (the 72-92 ms
    pauses of the oldest generation in benchmarks/serve_clients.py); garbage made later is
    still collected."""
    import gc
    import weakref

    from vdock.runtime import settle_heap

    class Node:
        pass

    alive = [Node() for _ in range(100)]
    try:
        settle_heap()
        assert gc.get_freeze_count() >= len(alive)
        assert not any(o is alive for o in gc.get_objects(2)) and not any(o is alive for o in gc.get_objects(0))
        later = Node()
        later.me = later  # a cycle: only the collector frees it
        gone = weakref.ref(later)
        del later
        gc.collect()
        assert gone() is None
    finally:
        gc.unfreeze()

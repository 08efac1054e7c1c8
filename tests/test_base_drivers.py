"""The CAN base drivers on python-can's virtual bus, against an emulated AgileX."""

import threading
import time
import uuid

import can
import pytest

from vdock.drivers.base.agilex_errors import decode_errors
from vdock.drivers.base.can_base import AgileXBase, DbcBase
from vdock.drivers.interfaces import DeviceError
from vdock.sim.emulators import AgileXEmulator


@pytest.fixture
def agx(cfg):
    ch = f"t-{uuid.uuid4().hex[:6]}"
    emu = AgileXEmulator("virtual", ch)
    cfg.base.interface, cfg.base.channel = "virtual", ch
    yield emu, cfg
    emu.close()


class Loop:
    """The control loop's part: send() at 20 Hz in a thread until stalled (the process stays alive)."""

    def __init__(self, base, v_cm_s=20.0, w_rad_s=0.0):
        self.base, self.v, self.w = base, v_cm_s, w_rad_s
        self.last_send = None
        self._stall = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stall.is_set():
            self.base.send(self.v, self.w)
            self.last_send = time.monotonic()
            time.sleep(0.05)

    def stall(self):
        self._stall.set()
        self._thread.join()


def _frames(bus, seconds, ids=(0x111,)):
    out = []
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        m = bus.recv(timeout=0.01)
        if m is not None and m.arbitration_id in ids:
            out.append((time.monotonic(), m))
    return out


def _until(pred, timeout_s=1.0):
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if pred():
            return True
        time.sleep(0.005)
    return pred()


def test_agilex_enable_command_and_feedback(agx):
    emu, cfg = agx
    spy = can.Bus(interface="virtual", channel=cfg.base.channel)
    b = AgileXBase(cfg.base)
    assert emu.mode == 1 and b.control_mode == 1  # CAN mode asked through 0x421 and confirmed by 0x211
    loop = Loop(b, 15.0, 0.05)
    frames = [m for _, m in _frames(spy, 0.3)]
    loop.stall()
    # the manual's examples: 0.15 m/s is 00 96, 0.05 rad/s is 00 32, big-endian
    assert bytes(frames[-1].data) == bytes.fromhex("0096003200000000")
    assert len(frames) >= 10  # sent periodically at 50 Hz (>= 10 in 0.3 s)
    fb = b.feedback()
    assert fb.v_cm_s == pytest.approx(15.0) and fb.w_rad_s == pytest.approx(0.05) and not fb.estop
    emu.estop = True
    time.sleep(0.25)
    assert b.feedback().estop
    b.close()
    spy.shutdown()


def test_stalled_loop_stops_the_base_within_500ms(agx):
    """The periodic 0x111 goes to zero when send() is quiet for base.send_deadline_s, then stops."""
    emu, cfg = agx
    spy = can.Bus(interface="virtual", channel=cfg.base.channel)
    b = AgileXBase(cfg.base)
    loop = Loop(b)
    assert _until(lambda: emu.v == pytest.approx(0.2))
    loop.stall()  # the loop hangs: no send(), the process and the driver alive
    frames = _frames(spy, 1.2)
    stopped = emu.stopped_at - loop.last_send
    assert emu.stop_cause == "zero command" and stopped < 0.5, stopped
    assert stopped == pytest.approx(cfg.base.send_deadline_s, abs=0.1)
    after = [(t, bytes(m.data)) for t, m in frames if t > loop.last_send + cfg.base.send_deadline_s + 0.03]
    assert after and all(d == bytes(8) for _, d in after)  # zeros...
    quiet_from = loop.last_send + cfg.base.send_deadline_s + cfg.base.zero_hold_s + 0.05
    assert not [t for t, _ in frames if t > quiet_from]  # ...then nothing
    b.send(10.0, 0.0)  # the loop is back: the command resumes
    assert _until(lambda: emu.v == pytest.approx(0.1))
    time.sleep(0.1)
    assert b.sender.sending
    b.close()
    spy.shutdown()


def test_an_older_command_never_follows_a_newer_one(agx):
    """send() and the periodic frame share one lock: after stop() no stale motion frame goes out."""
    emu, cfg = agx
    spy = can.Bus(interface="virtual", channel=cfg.base.channel)
    b = AgileXBase(cfg.base)
    for k in range(1, 400):
        b.send(0.1 * k, 0.0)  # strictly increasing
        time.sleep(0.001)
    b.stop()
    sent = [int.from_bytes(m.data[:2], "big", signed=True) for _, m in _frames(spy, 0.1)]
    b.close()
    spy.shutdown()
    first_zero = sent.index(0, sent.index(1))  # the zeros before any command are the start-up ones
    assert sent[:first_zero] == sorted(sent[:first_zero]) and set(sent[first_zero:]) == {0}, sent


def test_emulator_feedback_without_commands_standby_and_its_own_timeout(agx):
    emu, cfg = agx
    peer = can.Bus(interface="virtual", channel=cfg.base.channel)
    frames = _frames(peer, 0.5, (0x211, 0x221, 0x311))
    count = {i: sum(1 for _, m in frames if m.arbitration_id == i) for i in (0x211, 0x221, 0x311)}
    assert 3 <= count[0x211] <= 6 and 17 <= count[0x221] <= 27 and 17 <= count[0x311] <= 27, count
    assert all(m.data[1] == 0 for _, m in frames if m.arbitration_id == 0x211)  # standby at power-up
    peer.send(can.Message(arbitration_id=0x111, data=bytes.fromhex("00c8000000000000"), is_extended_id=False))
    time.sleep(0.05)
    assert emu.v == 0.0  # standby ignores commands
    peer.send(can.Message(arbitration_id=0x421, data=bytes([1]) + bytes(7), is_extended_id=False))
    peer.send(can.Message(arbitration_id=0x111, data=bytes.fromhex("00c8000000000000"), is_extended_id=False))
    assert _until(lambda: emu.v == pytest.approx(0.2), 0.2)
    t_cmd = emu.last_cmd
    assert _until(lambda: emu.v == 0.0, 1.0)
    assert emu.stop_cause == "command timeout" and 0.5 <= emu.stopped_at - t_cmd < 0.6
    odo = [m for _, m in _frames(peer, 0.1, (0x311,))]
    assert int.from_bytes(odo[-1].data[:4], "big", signed=True) == pytest.approx(100, abs=6)  # 0.2 m/s for 0.5 s
    peer.shutdown()


@pytest.mark.parametrize("inject,name", [
    (lambda e: setattr(e, "rc_on", True), "RC has priority"),
    (lambda e: (setattr(e, "accept_mode_set", False), setattr(e, "mode", 0)), "standby"),
])
def test_rc_priority_and_standby_are_named_faults_and_0x421_is_resent(agx, inject, name):
    emu, cfg = agx
    b = AgileXBase(cfg.base)
    n0 = len(emu.mode_sets)
    inject(emu)
    assert _until(lambda: name in b.feedback().fault)
    assert "CAN commands ignored" in b.feedback().fault and name in b.describe()
    b.send(20.0, 0.0)
    time.sleep(0.3)
    assert emu.v == 0.0 and len(emu.mode_sets) >= n0 + 2  # re-sent while the base reports another mode
    emu.rc_on, emu.accept_mode_set = False, True
    assert _until(lambda: b.feedback().fault == "" and emu.mode == 1)  # the re-sent 0x421 takes
    b.close()


def test_warnings_go_on_faults_stop(agx):
    emu, cfg = agx
    b = AgileXBase(cfg.base)
    emu.raise_error(0x0200 | 0x0400)  # byte 4 bits 1 and 2
    assert _until(lambda: b.feedback().warning == "under-voltage warning; RC link lost")
    assert b.feedback().fault == "" and "warning under-voltage warning" in b.describe()
    loop = Loop(b)
    assert _until(lambda: emu.v == pytest.approx(0.2))  # a warning does not stop the base
    emu.raise_error(0x0100)
    assert _until(lambda: b.feedback().fault == "exception; under-voltage fault")
    assert _until(lambda: emu.v == 0.0)
    loop.stall()
    b.close()


def test_latched_fault_is_cleared_only_with_the_flag(agx):
    emu, cfg = agx
    emu.raise_error(0x0100)
    emu.end_cause(0x0100)  # charged again, but the fault is latched
    b = AgileXBase(cfg.base)
    time.sleep(1.2)
    assert "under-voltage fault" in b.feedback().fault and emu.clear_codes == [] and b.clears == 0
    b.close()
    cfg.base.clear_errors = True
    b = AgileXBase(cfg.base)
    assert _until(lambda: b.feedback().fault == "")
    assert emu.clear_codes[:1] == [0] and emu.latched == 0
    b.close()


def test_hunter_error_map(cfg):
    ch = f"t-{uuid.uuid4().hex[:6]}"
    emu = AgileXEmulator("virtual", ch, model="hunter")
    cfg.base.interface, cfg.base.channel, cfg.base.model, cfg.base.clear_errors = "virtual", ch, "hunter", True
    emu.raise_error(0x0800)
    b = AgileXBase(cfg.base)
    assert _until(lambda: b.feedback().warning == "under-voltage warning") and b.feedback().fault == ""
    emu.raise_error(0x0004)
    assert _until(lambda: "motor 1 communication fault" in b.feedback().fault)
    emu.end_cause(0x0004)
    assert _until(lambda: b.feedback().fault == "", 2.5) and 0xFF in emu.clear_codes  # Hunter's "clear all"
    b.close()
    emu.close()


def test_error_bits_by_model():
    r = decode_errors("scout", 0x0200)
    assert r.warnings == ["under-voltage warning"] and r.faults == []
    r = decode_errors("tracer", 0x0101)  # byte 4 bit 0, and byte 5 (reserved) bit 0
    assert r.faults == ["under-voltage fault", "unknown error bit (byte 5 bit 0)"]
    assert decode_errors("hunter", 0x0001).faults == ["under-voltage fault"]
    assert decode_errors("hunter", 0x1000).warnings == ["RC link lost"]


def test_command_beyond_the_dbc_range_is_a_device_error(agx):
    emu, cfg = agx
    cfg.base.v_scale_cm_s = 1.0  # misconfigured: cm/s taken for m/s
    b = AgileXBase(cfg.base)
    with pytest.raises(DeviceError, match=r"MotionCommand.linear_velocity = 50.*beyond.*base.v_scale_cm_s"):
        b.send(50.0, 0.0)
    b.send(30.0, 0.0)  # 30 "m/s" fits the field: the DBC cannot tell
    b.close()


def test_agilex_base_stops_without_commands(agx):
    emu, cfg = agx
    b = AgileXBase(cfg.base)
    b.send(20.0, 0.0)
    time.sleep(0.05)
    assert emu.v == pytest.approx(0.2)
    b.close()  # stops the periodic task: the base times out 500 ms later by itself
    time.sleep(0.7)
    assert emu.v == 0.0


def test_no_udp_multicast(cfg):
    cfg.base.interface = "udp_multicast"
    with pytest.raises(DeviceError, match="udp_multicast"):
        AgileXBase(cfg.base)


DBC = """VERSION ""
NS_ :
BS_:
BU_: HOST BASE
BO_ 512 Drive: 4 HOST
 SG_ speed : 0|16@1- (0.01,0) [-300|300] "cm/s" BASE
 SG_ yaw_rate : 16|16@1- (0.001,0) [-30|30] "rad/s" BASE
BO_ 640 Status: 3 BASE
 SG_ speed : 0|16@1- (0.01,0) [-300|300] "cm/s" HOST
 SG_ estop : 16|1@1+ (1,0) [0|1] "" HOST
 SG_ docked : 17|1@1+ (1,0) [0|1] "" HOST
"""


def test_dbc_base_with_a_user_file(cfg, tmp_path):
    p = tmp_path / "mybase.dbc"
    p.write_text(DBC)
    ch = f"t-{uuid.uuid4().hex[:6]}"
    b_cfg = cfg.base
    b_cfg.protocol, b_cfg.interface, b_cfg.channel, b_cfg.dbc_file = "dbc", "virtual", ch, str(p)
    b_cfg.cmd_v_signal, b_cfg.cmd_w_signal = "Drive.speed", "Drive.yaw_rate"
    b_cfg.fb_v_signal, b_cfg.estop_signal, b_cfg.contact_signal = "Status.speed", "Status.estop", "Status.docked"
    b_cfg.v_scale_cm_s = 1.0  # the signal is in cm/s already
    peer = can.Bus(interface="virtual", channel=ch)
    b = DbcBase(b_cfg)
    b.send(12.5, -0.25)
    got = [b.db.decode_message(512, m.data) for _, m in _frames(peer, 0.15, (512,))]
    assert got[-1]["speed"] == pytest.approx(12.5) and got[-1]["yaw_rate"] == pytest.approx(-0.25)
    assert len(got) >= 6  # re-sent each period until the deadline
    with pytest.raises(DeviceError, match=r"Drive.speed = 400.*\[-300, 300\]"):
        b.send(400.0, 0.0)  # inside the int16 field, beyond the DBC's declared range
    st = b.db.get_message_by_name("Status")
    peer.send(can.Message(arbitration_id=640, data=st.encode({"speed": 11.0, "estop": 0, "docked": 1}),
                          is_extended_id=False))
    time.sleep(0.1)
    fb = b.feedback()
    assert fb.v_cm_s == pytest.approx(11.0) and fb.contact and not fb.estop and fb.seq >= 1
    b.close()
    peer.shutdown()


def test_dbc_mapping_errors_name_the_key(cfg, tmp_path):
    p = tmp_path / "mybase.dbc"
    p.write_text(DBC)
    cfg.base.dbc_file, cfg.base.interface, cfg.base.channel = str(p), "virtual", "x"
    cfg.base.cmd_v_signal, cfg.base.cmd_w_signal = "Drive.nope", "Drive.yaw_rate"
    with pytest.raises(DeviceError, match="base.cmd_v_signal: message Drive has no signal 'nope'"):
        DbcBase(cfg.base)

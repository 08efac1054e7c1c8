"""The CAN base drivers on python-can's virtual bus, against an emulated AgileX."""

import time
import uuid

import can
import pytest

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


def test_agilex_enable_command_and_feedback(agx):
    emu, cfg = agx
    spy = can.Bus(interface="virtual", channel=cfg.base.channel)
    b = AgileXBase(cfg.base)
    time.sleep(0.05)
    assert emu.mode == 1  # CAN control mode enabled through 0x421
    b.send(15.0, 0.05)
    frames = []
    t_end = time.monotonic() + 0.3
    while time.monotonic() < t_end:
        m = spy.recv(timeout=0.05)
        if m is not None and m.arbitration_id == 0x111:
            frames.append(m)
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
    got = None
    t_end = time.monotonic() + 0.5
    while time.monotonic() < t_end:  # the latest Drive frame (the first ones are the initial zeros)
        m = peer.recv(timeout=0.05)
        if m is not None and m.arbitration_id == 512:
            got = b.db.decode_message(512, m.data)
    assert got["speed"] == pytest.approx(12.5) and got["yaw_rate"] == pytest.approx(-0.25)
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

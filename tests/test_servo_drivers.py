"""The servo drivers against emulated devices on a pty, speaking the real bytes."""

import time

import pytest

from vdock.drivers.interfaces import DeviceError
from vdock.drivers.servo import protocol2 as p2
from vdock.drivers.servo.dynamixel2 import GOAL_POSITION, OPERATING_MODE, TORQUE_ENABLE, Dynamixel2Servo
from vdock.drivers.servo.maestro import MaestroServo
from vdock.sim.emulators import DynamixelEmulator, MaestroEmulator


@pytest.fixture
def dxl(cfg):
    emu = DynamixelEmulator(1)
    cfg.servo.port = emu.port
    yield emu, cfg
    emu.close()


def test_dynamixel_setup_and_angles(dxl):
    emu, cfg = dxl
    s = Dynamixel2Servo(cfg.servo)
    assert s.model == "XL430-W250"
    addrs = [a for a, _ in emu.writes[:4]]
    assert addrs[0] == TORQUE_ENABLE and OPERATING_MODE in addrs and emu.writes[3] == (TORQUE_ENABLE, b"\x01")
    s.set_angle_deg(30.0)
    goal = p2.s32(emu.writes[-1][1])
    assert emu.writes[-1][0] == GOAL_POSITION and goal == round((180 + 30) / (360 / 4096))
    assert s.read_angle_deg() == pytest.approx(30.0, abs=0.09)
    s.set_angle_deg(500)  # clamped to the configured limit
    assert s.read_angle_deg() == pytest.approx(cfg.servo.max_deg, abs=0.09)
    s.close()


def test_dynamixel_direction_and_offset(dxl):
    emu, cfg = dxl
    cfg.servo.direction, cfg.servo.zero_offset_deg = -1, 150.0
    emu.zero, emu.direction = 150.0, -1
    s = Dynamixel2Servo(cfg.servo)
    s.set_angle_deg(20.0)
    assert p2.s32(emu.writes[-1][1]) == round((150 - 20) / (360 / 4096))
    assert s.read_angle_deg() == pytest.approx(20.0, abs=0.09)
    s.close()


@pytest.mark.parametrize("fault,needle", [("silent", "no answer"), ("garble", "no answer|CRC|length"), ("bad_crc", "CRC")])
def test_dynamixel_faults(dxl, fault, needle):
    emu, cfg = dxl
    s = Dynamixel2Servo(cfg.servo)
    setattr(emu, fault, True)
    t0 = time.monotonic()
    with pytest.raises(DeviceError, match=needle) as ei:
        s.read_angle_deg()
    assert time.monotonic() - t0 < (cfg.servo.retries + 1) * cfg.servo.timeout_s + 0.1
    assert "servo dynamixel2" in str(ei.value)
    setattr(emu, fault, False)
    assert s.read_angle_deg() == pytest.approx(0.0, abs=0.1)  # recovers
    s.close()


def test_dynamixel_port_vanishes(dxl):
    emu, cfg = dxl
    s = Dynamixel2Servo(cfg.servo)
    emu.vanish()
    with pytest.raises(DeviceError, match="serial port failed|no answer"):
        s.read_angle_deg()
    s.close()


def test_dynamixel_hardware_alert(dxl):
    emu, cfg = dxl
    s = Dynamixel2Servo(cfg.servo)
    emu.hw_error = 1 << 5
    with pytest.raises(DeviceError, match="overload"):
        s.read_angle_deg()
    s.close()


def test_dynamixel_missing_port(cfg):
    cfg.servo.port = "/dev/does-not-exist"
    with pytest.raises(DeviceError, match="cannot open /dev/does-not-exist"):
        Dynamixel2Servo(cfg.servo)


def test_maestro(cfg):
    emu = MaestroEmulator(2)
    cfg.servo.port, cfg.servo.id = emu.port, 2
    s = MaestroServo(cfg.servo)
    s.set_angle_deg(0.0)
    time.sleep(0.02)
    assert emu.target_q == 1500 * 4  # the manual's 84 02 70 2E
    s.set_angle_deg(-25.0)
    assert s.read_angle_deg() == pytest.approx(-25.0, abs=0.05)
    emu.errors = 1 << 5
    with pytest.raises(DeviceError, match="serial timeout"):
        s.check_errors()
    emu.silent = True
    with pytest.raises(DeviceError, match="no answer"):
        s.read_angle_deg()
    s.close()
    emu.close()


def test_maestro_wire_bytes():
    from vdock.drivers.servo.maestro import _v14
    assert bytes([0x84, 0x02]) + _v14(1500 * 4) == bytes.fromhex("8402702E")
    assert bytes([0x87, 0x05]) + _v14(140) == bytes.fromhex("87050C01")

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


def _settle(s, target_deg, timeout_s=3.0):
    """Read until the servo is at ``target_deg``; the seconds it took."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if abs(s.read_angle_deg() - target_deg) < 0.09:
            return time.monotonic() - t0
        time.sleep(0.005)
    raise AssertionError(f"servo at {s.read_angle_deg():.2f}, not {target_deg}")


def test_dynamixel_setup_and_angles(dxl):
    emu, cfg = dxl
    s = Dynamixel2Servo(cfg.servo)
    assert s.model == "XL430-W250"
    addrs = [a for a, _ in emu.writes[:4]]
    assert addrs[0] == TORQUE_ENABLE and OPERATING_MODE in addrs and emu.writes[3] == (TORQUE_ENABLE, b"\x01")
    s.set_angle_deg(30.0)
    goal = p2.s32(emu.writes[-1][1])
    assert emu.writes[-1][0] == GOAL_POSITION and goal == round((180 + 30) / (360 / 4096))
    _settle(s, 30.0)
    s.set_angle_deg(500)  # clamped to the configured limit
    _settle(s, cfg.servo.max_deg)
    s.close()


def test_dynamixel_moves_at_profile_velocity(dxl):
    emu, cfg = dxl
    cfg.servo.speed_deg_s = 90.0
    s = Dynamixel2Servo(cfg.servo)
    s.set_angle_deg(45.0)
    t = _settle(s, 45.0)
    assert 0.4 < t < 0.8, t  # 45 deg at 90 deg/s (Profile Velocity 65 x 0.229 rpm = 89.3 deg/s)
    s.close()


def test_dynamixel_direction_and_offset(dxl):
    emu, cfg = dxl
    cfg.servo.direction, cfg.servo.zero_offset_deg = -1, 150.0
    emu.zero, emu.direction = 150.0, -1
    s = Dynamixel2Servo(cfg.servo)
    s.set_angle_deg(20.0)
    assert p2.s32(emu.writes[-1][1]) == round((150 - 20) / (360 / 4096))
    _settle(s, 20.0)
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
    assert not emu.torque  # the overload is in the Shutdown mask: torque cleared
    s.close()


@pytest.mark.parametrize("allowed", [False, True])
def test_dynamixel_in_alarm_at_start_is_rebooted_only_when_allowed(dxl, allowed):
    emu, cfg = dxl
    emu.trip(1 << 5)
    cfg.servo.reboot_on_error = allowed
    if not allowed:
        with pytest.raises(DeviceError, match=r"in alarm \(overload\).*servo.reboot_on_error"):
            Dynamixel2Servo(cfg.servo)
        assert emu.reboots == 0
        return
    s = Dynamixel2Servo(cfg.servo)
    assert emu.reboots == 1 and emu.torque and emu.hw_error == 0
    assert "rebooted out of alarm (overload)" in s.describe()
    s.set_angle_deg(10.0)
    _settle(s, 10.0)
    s.close()


def test_dynamixel_write_that_returns_late_is_no_fault(dxl, monkeypatch):
    """pyserial raises "Write timeout" when the write timeout has passed by the time a write
    returns, every byte written or not.  A write that returns 40 ms late (the process waiting for
    the interpreter on a loaded machine) ended HIL runs with "serial port failed: Write
    timeout" at the 30-ms servo timeout; writes have at least 0.5 s now."""
    import os
    import serial.serialposix as sp

    class LateWrites:
        def __getattr__(self, name):
            return getattr(os, name)

        @staticmethod
        def write(fd, data):
            n = os.write(fd, data)
            time.sleep(0.04)
            return n

    emu, cfg = dxl
    cfg.servo.timeout_s = 0.03
    s = Dynamixel2Servo(cfg.servo)
    monkeypatch.setattr(sp, "os", LateWrites())
    s.set_angle_deg(20.0)  # (a DeviceError before)
    assert emu.writes[-1][0] == GOAL_POSITION and s.port.write_timeout == 0.5
    monkeypatch.undo()
    _settle(s, 20.0)
    s.close()


def test_dynamixel_reads_do_not_reconfigure_the_port(dxl):
    """pyserial's timeout setter is a tcsetattr: once per read was the old behaviour."""
    emu, cfg = dxl
    s = Dynamixel2Servo(cfg.servo)
    calls = []
    original = s.port._reconfigure_port
    s.port._reconfigure_port = lambda *a, **k: (calls.append(1), original(*a, **k))
    for _ in range(20):
        s.read_angle_deg()
    emu.silent = True
    t0 = time.monotonic()
    with pytest.raises(DeviceError, match="no answer"):
        s.read_angle_deg()
    elapsed = time.monotonic() - t0
    assert calls == [] and elapsed < (cfg.servo.retries + 1) * (cfg.servo.timeout_s + 0.01) + 0.05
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

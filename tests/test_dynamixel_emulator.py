"""The emulated XL430-W250 is as strict as the real one: talked to byte by byte over its pty."""

import os
import random
import time

import pytest
import serial

from vdock.drivers.servo import protocol2 as p2
from vdock.sim.dynamixel_emulator import (ACCESS_ERROR, CRC_ERROR, INSTRUCTION_ERROR, LENGTH_ERROR, LIMIT_ERROR,
                                          RANGE_ERROR, DynamixelEmulator)

GOAL, TORQUE, MODE, PROFILE_V, PRESENT, MOVING = 116, 64, 11, 112, 132, 122


class Wire:
    """A serial port on the emulator's pty: instruction packets out, status packets back."""

    def __init__(self, emu):
        self.port = serial.Serial(emu.port, 57600, timeout=0.005)
        self.rx = b""

    def ask(self, pkt: bytes, timeout_s: float = 0.1):
        self.port.reset_input_buffer()
        self.rx = b""
        self.port.write(pkt)
        return self.status(timeout_s)

    def status(self, timeout_s: float = 0.1):
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            st, self.rx = p2.parse_status(self.rx)
            if st is not None:
                return st
            self.rx += self.port.read(64)
        return None

    def read(self, addr, n, dxl_id=1):
        return self.ask(p2.packet(dxl_id, p2.READ, p2.u16(addr) + p2.u16(n)))

    def write(self, addr, data, dxl_id=1):
        return self.ask(p2.packet(dxl_id, p2.WRITE, p2.u16(addr) + data))

    def position(self):
        return p2.s32(self.read(PRESENT, 4).params)

    def close(self):
        self.port.close()


@pytest.fixture
def wire():
    emu = DynamixelEmulator(1)
    w = Wire(emu)
    yield emu, w
    w.close()
    emu.close()


def test_control_table_initial_values_and_its_end(wire):
    emu, w = wire
    u = lambda st: int.from_bytes(st.params, "little")  # noqa: E731
    assert u(w.read(0, 2)) == 1060 and u(w.read(8, 1)) == 1 and u(w.read(11, 1)) == 3
    assert u(w.read(44, 4)) == 265 and u(w.read(48, 4)) == 4095 and u(w.read(52, 4)) == 0
    assert u(w.read(63, 1)) == 52 and u(w.read(84, 2)) == 640 and u(w.read(80, 2)) == 4000
    assert u(w.read(168, 2)) == 224 and u(w.read(632, 2)) == 661  # Indirect Address 1 and 56
    st = w.read(661, 1)
    assert st.error == 0 and st.params == b"\x00"  # Indirect Data 56, the last address
    assert w.read(662, 1).error == ACCESS_ERROR and w.read(660, 4).error == ACCESS_ERROR
    assert w.read(700, 2).params == b""


def test_goal_limits_eeprom_lock_and_access(wire):
    emu, w = wire
    assert w.write(TORQUE, b"\x01").error == 0
    assert w.write(GOAL, p2.u32(4096)).error == LIMIT_ERROR
    assert w.write(GOAL, p2.u32(-1)).error == LIMIT_ERROR
    assert w.write(GOAL, p2.u32(4095)).error == 0
    assert w.write(MODE, b"\x01").error == ACCESS_ERROR  # EEPROM while torque is on
    assert w.write(PRESENT, p2.u32(0)).error == ACCESS_ERROR  # read-only
    assert w.write(14, b"\x00").error == ACCESS_ERROR  # undefined
    assert w.write(GOAL, p2.u16(100)).error == LENGTH_ERROR  # half of a 4-byte item
    assert w.write(TORQUE, b"\x02").error == RANGE_ERROR
    assert w.write(TORQUE, b"\x00").error == 0
    assert w.write(MODE, b"\x05").error == RANGE_ERROR  # not an XL430 operating mode
    assert w.write(MODE, b"\x04").error == 0 and w.read(MODE, 1).params == b"\x04"
    assert (GOAL, p2.u32(4096)) not in emu.writes


def test_moves_at_profile_velocity_not_with_torque_off_and_reaches_goal_0(wire):
    emu, w = wire
    start = w.position()
    assert start == 2048
    assert w.write(GOAL, p2.u32(3072)).error == 0  # torque off: stored, no motion
    time.sleep(0.2)
    assert w.position() == start
    assert w.write(PROFILE_V, p2.u32(100)).error == 0  # 22.9 rpm = 1563 ticks/s
    assert w.write(TORQUE, b"\x01").error == 0
    assert p2.s32(w.read(GOAL, 4).params) == start  # torque on: the goal is where the horn is, no jump
    t0 = time.monotonic()
    assert w.write(GOAL, p2.u32(3072)).error == 0
    time.sleep(0.3)
    mid = w.position()
    assert 2048 + 0.2 * 1563 < mid < 2048 + 0.6 * 1563 and w.read(MOVING, 1).params == b"\x01"
    while w.position() != 3072 and time.monotonic() - t0 < 2:
        time.sleep(0.01)
    assert 0.6 < time.monotonic() - t0 < 1.1  # 1024 ticks at 1563 ticks/s: 0.66 s
    assert w.read(MOVING, 1).params == b"\x00"
    assert w.write(GOAL, p2.u32(0)).error == 0
    t0 = time.monotonic()
    while w.position() != 0 and time.monotonic() - t0 < 4:
        time.sleep(0.01)
    assert w.position() == 0  # goal 0 is a goal like any other


def test_hardware_error_clears_torque_until_reboot(wire):
    emu, w = wire
    w.write(TORQUE, b"\x01")
    w.write(PROFILE_V, p2.u32(50))
    emu.trip(1 << 5)  # overload, in the default Shutdown mask 52
    st = w.ask(p2.packet(1, p2.PING))
    assert st.alert and w.read(TORQUE, 1).params == b"\x00" and w.read(70, 1).params == bytes([1 << 5])
    w.write(TORQUE, b"\x01")
    assert w.read(TORQUE, 1).params == b"\x00"  # stays off in alarm
    before = w.position()
    w.write(GOAL, p2.u32(before + 500))
    time.sleep(0.1)
    assert w.position() == before
    assert w.write(MODE, b"\x04").error == 0x80  # no error but the Alert; EEPROM: writable now that torque is off, kept by the reboot
    assert w.ask(p2.packet(1, p2.REBOOT)).error & 0x7F == 0
    assert w.ask(p2.packet(1, p2.PING), 0.02) is None  # rebooting
    time.sleep(emu.REBOOT_S)
    st = w.ask(p2.packet(1, p2.PING))
    assert not st.alert and emu.reboots == 1
    assert w.read(70, 1).params == b"\x00" and w.read(PROFILE_V, 4).params == p2.u32(0)  # RAM back to initial
    assert w.read(MODE, 1).params == b"\x04"


def test_malformed_packets_never_stop_it(wire):
    emu, w = wire
    ping = p2.packet(1, p2.PING)
    bad_crc = ping[:-1] + bytes([ping[-1] ^ 0xFF])
    assert w.ask(bad_crc).error == CRC_ERROR
    assert w.ask(p2.packet(1, p2.READ, b"\x84\x00")).error == LENGTH_ERROR  # 2 of READ's 4 parameters
    assert w.ask(p2.packet(1, 0x77, b"\x01")).error == INSTRUCTION_ERROR
    assert w.ask(b"\xff\xff\xfd\x00\x01\x01\x00\x01\x00\x00") is None  # length 1: dropped
    assert w.ask(b"\xff\xff\xfd\x00\x01\xff\xff" + bytes(20)) is None  # length 65535: dropped
    rng = random.Random(3)
    for _ in range(300):  # valid CRC, random instruction and parameters; and plain noise
        w.port.write(p2.packet(rng.choice([1, 0xFE]), rng.randrange(256), os.urandom(rng.randrange(12))))
        w.port.write(bytes(rng.randrange(256) for _ in range(rng.randrange(8))))
    time.sleep(0.3)
    w.port.write(b"\xff\xff\xfd")  # a dangling header fragment before the next packet
    st = w.ask(p2.packet(1, p2.PING), 0.3)
    assert st is not None and p2.u16(1060) == st.params[:2]
    assert emu.internal_errors == 0


def test_broadcast_ping_sync_and_bulk_read_and_status_return_level(wire):
    emu, w = wire
    st = w.ask(p2.packet(0xFE, p2.PING))
    assert st.dxl_id == 1 and st.params[:2] == p2.u16(1060)
    assert w.ask(p2.packet(0xFE, p2.WRITE, p2.u16(65) + b"\x01"), 0.05) is None  # broadcast: no answer...
    assert w.read(65, 1).params == b"\x01"  # ...but applied
    st = w.ask(p2.packet(0xFE, 0x82, p2.u16(PRESENT) + p2.u16(4) + bytes([1, 2])))
    assert st.dxl_id == 1 and p2.s32(st.params) == 2048
    st = w.ask(p2.packet(0xFE, 0x92, bytes([1]) + p2.u16(0) + p2.u16(2)))
    assert st.params == p2.u16(1060)
    w.ask(p2.packet(0xFE, 0x83, p2.u16(65) + p2.u16(1) + bytes([1, 0])), 0.05)  # sync write LED off
    assert w.read(65, 1).params == b"\x00"
    w.write(68, b"\x01")  # Status Return Level 1: READ and PING only
    assert w.read(68, 1).params == b"\x01"
    assert w.write(65, b"\x01") is None and w.read(65, 1).params == b"\x01"

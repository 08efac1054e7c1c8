"""An emulated Dynamixel XL430-W250 (Protocol 2.0) on the far end of a pty, as strict as the real one.

From the ROBOTIS e-manual (xl430-w250.md, protocol2.md; shared/design/protocols.md):

- the real control table: every item with its size, access and initial value, up to Indirect
  Data 56 at address 661; a read or write past it, a write to a read-only or undefined address,
  or an EEPROM write (addresses below 64) with torque on is an **access error**; a write that
  covers only part of an item a **data length error**; a value outside an item's range a **data
  range error**; a goal outside the position limits (0-4095 by default) a **data limit error**;
- position control moves at Profile Velocity (0: the Velocity Limit), and not at all with
  torque off; Present Position follows, whatever the goal (0 included);
- PING (also broadcast, 0xFE), READ, WRITE, SYNC READ/WRITE, BULK READ/WRITE and REBOOT;
  broadcast READ/WRITE get no answer; Status Return Level is obeyed;
- a hardware error (``trip``) in the Shutdown mask clears torque and sets the Alert bit of every
  status until a REBOOT, which also restores the RAM area to its initial values;
- a malformed packet (bad length, bad CRC, missing parameters, garbage) never stops it: a bad
  CRC addressed to it gets a CRC error, missing parameters a data length error (the e-manual
  does not say which; this is the emulator's choice), an unknown instruction an instruction error.

Indirect addresses are stored but do not alias their data; Bus Watchdog is stored, not enforced.
It can drive a :class:`World` (the simulated robot's pan servo) and misbehave like any
:class:`PtyDevice` (silent, garbled, bad CRC, vanished).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Optional

from vdock.drivers.servo import protocol2 as p2
from vdock.drivers.servo.dynamixel2 import (DEG_PER_TICK, GOAL_POSITION, HW_ERROR, OPERATING_MODE, PRESENT_POSITION,
                                            PROFILE_VELOCITY, TORQUE_ENABLE)
from vdock.sim.pty_device import PtyDevice

BROADCAST = 0xFE
SYNC_READ, SYNC_WRITE, BULK_READ, BULK_WRITE = 0x82, 0x83, 0x92, 0x93
RESULT_FAIL, INSTRUCTION_ERROR, CRC_ERROR, RANGE_ERROR, LENGTH_ERROR, LIMIT_ERROR, ACCESS_ERROR = 1, 2, 3, 4, 5, 6, 7
TABLE_SIZE = 662  # addresses 0-661
EEPROM_END = 64
RPM_PER_UNIT = 0.229
VELOCITY_LIMIT, MAX_POSITION, MIN_POSITION, SHUTDOWN = 44, 48, 52, 63
STATUS_RETURN_LEVEL, MOVING, PRESENT_VELOCITY = 68, 122, 128
REALTIME_TICK, INPUT_VOLTAGE, TEMPERATURE = 120, 144, 146
OPERATING_MODES = (1, 3, 4, 16)  # velocity, position, extended position, PWM


@dataclass(frozen=True)
class Item:
    addr: int
    size: int
    writable: bool
    initial: int = 0
    lo: Optional[int] = None
    hi: Optional[int] = None
    signed: bool = False


def _items() -> list[Item]:
    t = [Item(0, 2, False, 1060), Item(2, 4, False), Item(6, 1, False, 46), Item(7, 1, True, 1, 0, 252),
         Item(8, 1, True, 1, 0, 7), Item(9, 1, True, 250, 0, 254), Item(10, 1, True, 0, 0, 13),
         Item(11, 1, True, 3, 0, 16), Item(12, 1, True, 255, 0, 255), Item(13, 1, True, 2, 1, 2),
         Item(20, 4, True, 0, -1044479, 1044479, True), Item(24, 4, True, 10, 0, 1023), Item(31, 1, True, 72, 0, 100),
         Item(32, 2, True, 140, 60, 140), Item(34, 2, True, 60, 60, 140), Item(36, 2, True, 885, 0, 885),
         Item(44, 4, True, 265, 0, 1023), Item(48, 4, True, 4095, 0, 4095), Item(52, 4, True, 0, 0, 4095),
         Item(60, 1, True, 0, 0, 3), Item(63, 1, True, 52, 0, 255),
         # RAM
         Item(64, 1, True, 0, 0, 1), Item(65, 1, True, 0, 0, 1), Item(68, 1, True, 2, 0, 2), Item(69, 1, False),
         Item(70, 1, False), Item(76, 2, True, 1000, 0, 16383), Item(78, 2, True, 100, 0, 16383),
         Item(80, 2, True, 4000, 0, 16383), Item(82, 2, True, 0, 0, 16383), Item(84, 2, True, 640, 0, 16383),
         Item(88, 2, True, 0, 0, 16383), Item(90, 2, True, 0, 0, 16383), Item(98, 1, True, 0, 0, 127),
         Item(100, 2, True, 0, signed=True), Item(104, 4, True, 0, signed=True), Item(108, 4, True, 0, 0, 32767),
         Item(112, 4, True, 0, 0, 32767), Item(116, 4, True, 0, signed=True), Item(120, 2, False),
         Item(122, 1, False), Item(123, 1, False), Item(124, 2, False, signed=True),
         Item(126, 2, False, signed=True), Item(128, 4, False, signed=True), Item(132, 4, False, signed=True),
         Item(136, 4, False, signed=True), Item(140, 4, False, signed=True), Item(144, 2, False),
         Item(146, 1, False), Item(147, 1, False)]
    for k in range(28):
        t += [Item(168 + 2 * k, 2, True, 224 + k, 64, 661), Item(224 + k, 1, True, 0, 0, 255)]
    for k in range(28):
        t += [Item(578 + 2 * k, 2, True, 634 + k, 64, 661), Item(634 + k, 1, True, 0, 0, 255)]
    return sorted(t, key=lambda i: i.addr)


ITEMS = _items()
_BY_BYTE: dict[int, Item] = {a: it for it in ITEMS for a in range(it.addr, it.addr + it.size)}


def _value(it: Item, data: bytes) -> int:
    return int.from_bytes(data, "little", signed=it.signed)


class DynamixelEmulator(PtyDevice):
    """An XL430-W250 (see the module docstring), position mode by default, ID ``dxl_id``."""

    MODEL = 1060
    REBOOT_S = 0.05  # deaf this long after a REBOOT

    def __init__(self, dxl_id: int = 1, world=None, zero_offset_deg: float = 180.0, direction: int = 1):
        self.id = dxl_id
        self.world = world
        self.zero, self.direction = zero_offset_deg, direction
        self.table = bytearray(TABLE_SIZE)
        for it in ITEMS:
            self._put(it, it.initial)
        self.table[7] = dxl_id
        self.position = float(round(zero_offset_deg / DEG_PER_TICK))  # ticks, where the horn is
        self._put_at(GOAL_POSITION, int(self.position))
        self._hw_error = 0
        self._t = time.monotonic()
        self._deaf_until = 0.0
        self.writes: list[tuple[int, bytes]] = []  # accepted writes (address, data)
        self.errors_sent: list[int] = []  # error codes of the status packets sent
        self.reboots = 0
        self.internal_errors = 0  # exceptions caught while handling a packet: should stay 0
        super().__init__()

    # ------------------------------------------------------------------ table
    def _put(self, it: Item, v: int) -> None:
        self.table[it.addr:it.addr + it.size] = (v & ((1 << (8 * it.size)) - 1)).to_bytes(it.size, "little")

    def _put_at(self, addr: int, v: int) -> None:
        self._put(_BY_BYTE[addr], v)

    def _get(self, addr: int) -> int:
        it = _BY_BYTE[addr]
        return _value(it, bytes(self.table[it.addr:it.addr + it.size]))

    @property
    def torque(self) -> bool:
        return bool(self.table[TORQUE_ENABLE])

    @property
    def hw_error(self) -> int:
        return self._hw_error

    @hw_error.setter
    def hw_error(self, bits: int) -> None:
        self.trip(bits)

    def trip(self, bits: int) -> None:
        """A hardware error: the Alert bit from now on; torque off if Shutdown (63) masks it."""
        self._hw_error |= bits
        self.table[HW_ERROR] = self._hw_error
        if bits & self.table[SHUTDOWN]:
            self._torque(False)

    def _torque(self, on: bool) -> None:
        self._refresh()
        self.table[TORQUE_ENABLE] = int(on)
        if on:  # no jump when torque comes on: the goal becomes where the horn is
            self._put_at(GOAL_POSITION, int(round(self.position)))
        if self.world is not None:
            with self.world.lock:
                self.world.servo_goal_deg = self.world.servo_deg

    def _eps_to_ticks(self, eps: float) -> float:
        return (self.zero + self.direction * eps) / DEG_PER_TICK

    def _ticks_to_eps(self, t: float) -> float:
        return (t * DEG_PER_TICK - self.zero) * self.direction

    def speed_ticks_s(self) -> float:
        units = self._get(PROFILE_VELOCITY) or self._get(VELOCITY_LIMIT)
        return units * RPM_PER_UNIT / 60.0 * 4096

    def _refresh(self) -> None:
        """Move the horn toward the goal at Profile Velocity (torque on, position modes); update readings."""
        now = time.monotonic()
        dt, self._t = now - self._t, now
        goal = self._get(GOAL_POSITION)
        moving = self.torque and self.table[OPERATING_MODE] in (3, 4)
        if self.world is not None:
            with self.world.lock:
                self.position = self._eps_to_ticks(self.world.servo_deg)
        elif moving:
            step = self.speed_ticks_s() * dt
            d = goal - self.position
            self.position = goal if abs(d) <= step else self.position + (step if d > 0 else -step)
        still = abs(goal - self.position) < 1 or not moving
        self._put_at(PRESENT_POSITION, int(round(self.position)))
        self._put_at(PRESENT_VELOCITY, 0 if still else int(self.speed_ticks_s() / 4096 * 60 / RPM_PER_UNIT))
        self.table[MOVING] = 0 if still else 1
        self._put_at(REALTIME_TICK, int(now * 1000) % 32768)
        self._put_at(INPUT_VOLTAGE, 111)
        self.table[TEMPERATURE] = 30

    # ------------------------------------------------------------------ writes
    def _check_write(self, addr: int, data: bytes) -> int:
        """The error a write would get (0: none)."""
        if not data or addr + len(data) > TABLE_SIZE:
            return ACCESS_ERROR if data else LENGTH_ERROR
        a = addr
        while a < addr + len(data):
            it = _BY_BYTE.get(a)
            if it is None or not it.writable:
                return ACCESS_ERROR
            if it.addr != a or a + it.size > addr + len(data):
                return LENGTH_ERROR  # only part of an item
            if it.addr < EEPROM_END and self.torque:
                return ACCESS_ERROR  # EEPROM is locked while torque is on
            v = _value(it, data[a - addr:a - addr + it.size])
            err = self._check_value(it, v)
            if err:
                return err
            a += it.size
        return 0

    def _check_value(self, it: Item, v: int) -> int:
        if it.addr == GOAL_POSITION:
            mode = self.table[OPERATING_MODE]
            lo, hi = (self._get(MIN_POSITION), self._get(MAX_POSITION)) if mode == 3 else (-1048575, 1048575)
            return LIMIT_ERROR if not lo <= v <= hi else 0
        if it.addr == 104:  # Goal Velocity within +-Velocity Limit
            return LIMIT_ERROR if abs(v) > self._get(VELOCITY_LIMIT) else 0
        if it.addr == 100:  # Goal PWM within +-PWM Limit
            return LIMIT_ERROR if abs(v) > self._get(36) else 0
        if it.addr == OPERATING_MODE and v not in OPERATING_MODES:
            return RANGE_ERROR
        if (it.lo is not None and v < it.lo) or (it.hi is not None and v > it.hi):
            return RANGE_ERROR
        return 0

    def _apply_write(self, addr: int, data: bytes) -> None:
        self.writes.append((addr, bytes(data)))
        torque_on = None
        if addr <= TORQUE_ENABLE < addr + len(data):
            torque_on = bool(data[TORQUE_ENABLE - addr])
        self._refresh()
        for a in range(addr, addr + len(data)):
            if a != TORQUE_ENABLE:
                self.table[a] = data[a - addr]
        if torque_on is not None and torque_on != self.torque:
            if not (torque_on and self._hw_error):  # an alarm keeps torque off until a reboot
                self._torque(torque_on)
        if addr <= GOAL_POSITION < addr + len(data) and self.world is not None and self.torque:
            with self.world.lock:
                self.world.servo_goal_deg = self._ticks_to_eps(self._get(GOAL_POSITION))
        if self.world is not None:
            with self.world.lock:
                self.world.servo_speed_deg_s = self.speed_ticks_s() * DEG_PER_TICK

    # ------------------------------------------------------------------ reads
    def _read(self, addr: int, n: int) -> tuple[int, bytes]:
        if n == 0:
            return LENGTH_ERROR, b""
        if addr + n > TABLE_SIZE:
            return ACCESS_ERROR, b""
        self._refresh()
        return 0, bytes(self.table[addr:addr + n])  # reserved bytes inside the table read 0

    # ------------------------------------------------------------------ packets
    def _status(self, error: int, params: bytes = b"") -> None:
        err = error | (0x80 if self._hw_error else 0)
        self.errors_sent.append(error)
        self.reply(p2.status_packet(self.id, err, params))

    def _answers(self, inst: int) -> bool:
        level = self.table[STATUS_RETURN_LEVEL]
        return inst == p2.PING or level == 2 or (level == 1 and inst == p2.READ)

    def handle(self, buf: bytes) -> bytes:
        while True:
            try:
                p, buf = p2.parse(buf)
            except p2.PacketError as exc:
                if "CRC" in str(exc) and len(buf) > 4 and buf[4] == self.id and time.monotonic() >= self._deaf_until:
                    self._status(CRC_ERROR)
                i = buf.find(p2.HEADER, 1)
                buf = buf[i:] if i > 0 else b""
                continue
            if p is None:
                return buf
            self.rx_count += 1
            if time.monotonic() < self._deaf_until:
                continue  # rebooting
            try:
                self._dispatch(*p)
            except Exception:  # noqa: BLE001 - a packet must never stop the servo
                self.internal_errors += 1

    def _dispatch(self, dxl_id: int, inst: int, params: bytes) -> None:
        if inst == p2.STATUS or dxl_id not in (self.id, BROADCAST):
            return
        mine = dxl_id == self.id
        if inst == p2.PING:
            self._status(0, p2.u16(self.MODEL) + bytes([self.table[6]]))
        elif inst == p2.READ:
            if len(params) != 4:
                return self._status(LENGTH_ERROR) if mine else None
            err, data = self._read(params[0] | params[1] << 8, params[2] | params[3] << 8)
            if mine and self._answers(inst):
                self._status(err, data)
        elif inst == p2.WRITE:
            if len(params) < 3:
                return self._status(LENGTH_ERROR) if mine and self._answers(inst) else None
            addr, data = params[0] | params[1] << 8, params[2:]
            err = self._check_write(addr, data)
            if not err:
                self._apply_write(addr, data)
            if mine and self._answers(inst):
                self._status(err)
        elif inst == p2.REBOOT:
            if mine and self._answers(inst):
                self._status(0)
            self._reboot()
        elif inst in (SYNC_READ, BULK_READ):
            req = self._bulk_request(params) if inst == BULK_READ else self._sync_request(params)
            if req is not None:
                err, data = self._read(*req)
                self._status(err, data)
        elif inst in (SYNC_WRITE, BULK_WRITE):
            req = self._bulk_write(params) if inst == BULK_WRITE else self._sync_write(params)
            if req is not None and not self._check_write(*req):
                self._apply_write(*req)
        elif mine:
            self._status(INSTRUCTION_ERROR)

    def _sync_request(self, params: bytes) -> Optional[tuple[int, int]]:
        if len(params) >= 5 and self.id in params[4:]:
            return params[0] | params[1] << 8, params[2] | params[3] << 8
        return None

    def _bulk_request(self, params: bytes) -> Optional[tuple[int, int]]:
        for k in range(0, len(params) - 4, 5):
            if params[k] == self.id:
                return params[k + 1] | params[k + 2] << 8, params[k + 3] | params[k + 4] << 8
        return None

    def _sync_write(self, params: bytes) -> Optional[tuple[int, bytes]]:
        if len(params) < 5:
            return None
        addr, n = params[0] | params[1] << 8, params[2] | params[3] << 8
        for k in range(4, len(params) - n, n + 1):
            if params[k] == self.id:
                return addr, params[k + 1:k + 1 + n]
        return None

    def _bulk_write(self, params: bytes) -> Optional[tuple[int, bytes]]:
        k = 0
        while k + 5 <= len(params):
            n = params[k + 3] | params[k + 4] << 8
            if params[k] == self.id:
                return params[k + 1] | params[k + 2] << 8, params[k + 5:k + 5 + n]
            k += 5 + n
        return None

    def _reboot(self) -> None:
        """Alarm cleared, RAM back to its initial values (EEPROM kept), deaf for REBOOT_S."""
        self._refresh()
        self.reboots += 1
        self._hw_error = 0
        for it in ITEMS:
            if it.addr >= EEPROM_END:
                self._put(it, it.initial)
        self._put_at(GOAL_POSITION, int(round(self.position)))
        if self.world is not None:
            with self.world.lock:
                self.world.servo_goal_deg = self.world.servo_deg
        self._deaf_until = time.monotonic() + self.REBOOT_S

"""Emulated devices that speak the real bytes, for tests and hardware-in-the-loop:

- a Dynamixel X servo (Protocol 2.0) and a Pololu Maestro on the far end of a pty;
- an AgileX base on a python-can bus (``virtual`` in tests).

Each can drive a :class:`World` (the simulated robot) and can be told to
misbehave: stop answering, garble bytes, send bad CRCs, vanish, report an
e-stop, fall silent.
"""

from __future__ import annotations

import os
import select
import threading
import time
import tty
from importlib import resources

import can
import cantools

from vdock.drivers.servo import protocol2 as p2
from vdock.drivers.servo.dynamixel2 import DEG_PER_TICK, GOAL_POSITION, HW_ERROR, PRESENT_POSITION


class PtyDevice:
    """A thread serving the master side of a pty; ``port`` is the slave's path for pyserial."""

    def __init__(self):
        self.master, self.slave = os.openpty()
        tty.setraw(self.master)
        tty.setraw(self.slave)
        self.port = os.ttyname(self.slave)
        self.silent = False
        self.garble = False
        self.bad_crc = False
        self.rx_count = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=type(self).__name__, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        buf = b""
        while not self._stop.is_set():
            try:
                r, _, _ = select.select([self.master], [], [], 0.02)
            except (OSError, ValueError):
                return
            if not r:
                continue
            try:
                data = os.read(self.master, 4096)
            except OSError:
                return
            buf = self.handle(buf + data)

    def reply(self, data: bytes) -> None:
        if self.silent:
            return
        if self.garble:
            data = bytes(b ^ 0x5A for b in data)
        elif self.bad_crc and len(data) > 2:
            data = data[:-1] + bytes([data[-1] ^ 0xFF])
        try:
            os.write(self.master, data)
        except OSError:
            pass

    def handle(self, buf: bytes) -> bytes:  # pragma: no cover - overridden
        return b""

    def vanish(self) -> None:
        """The device is unplugged: the port goes away under the driver."""
        self._stop.set()
        self._thread.join(timeout=1.0)
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def close(self) -> None:
        self.vanish()


class DynamixelEmulator(PtyDevice):
    """An XL430-W250 in position mode: ping, read, write, status packets with CRC."""

    MODEL = 1060

    def __init__(self, dxl_id: int = 1, world=None, zero_offset_deg: float = 180.0, direction: int = 1):
        self.id = dxl_id
        self.table = bytearray(256)
        self.world = world
        self.zero, self.direction = zero_offset_deg, direction
        self.position_ticks = int(round(zero_offset_deg / DEG_PER_TICK))
        self.hw_error = 0
        self.writes: list[tuple[int, bytes]] = []
        super().__init__()

    def _eps_to_ticks(self, eps: float) -> int:
        return int(round((self.zero + self.direction * eps) / DEG_PER_TICK))

    def _ticks_to_eps(self, t: int) -> float:
        return (t * DEG_PER_TICK - self.zero) * self.direction

    def handle(self, buf: bytes) -> bytes:
        while True:
            try:
                p, buf = p2.parse(buf)
            except p2.PacketError:
                i = buf.find(p2.HEADER, 1)
                buf = buf[i:] if i > 0 else b""
                continue
            if p is None:
                return buf
            self.rx_count += 1
            dxl_id, inst, params = p
            if dxl_id != self.id:
                continue
            err = 0x80 if self.hw_error else 0
            if inst == p2.PING:
                self.reply(p2.status_packet(self.id, err, p2.u16(self.MODEL) + b"\x2e"))
            elif inst == p2.WRITE:
                addr = params[0] | (params[1] << 8)
                data = params[2:]
                self.writes.append((addr, bytes(data)))
                self.table[addr:addr + len(data)] = data
                if addr == GOAL_POSITION and self.world is not None:
                    goal = p2.s32(data)
                    with self.world.lock:
                        self.world.servo_goal_deg = self._ticks_to_eps(goal)
                self.reply(p2.status_packet(self.id, err))
            elif inst == p2.READ:
                addr = params[0] | (params[1] << 8)
                n = params[2] | (params[3] << 8)
                if addr == PRESENT_POSITION:
                    if self.world is not None:
                        with self.world.lock:
                            self.position_ticks = self._eps_to_ticks(self.world.servo_deg)
                    else:
                        goal = p2.s32(bytes(self.table[GOAL_POSITION:GOAL_POSITION + 4]))
                        self.position_ticks = goal or self.position_ticks
                    data = p2.u32(self.position_ticks)[:n]
                elif addr == HW_ERROR:
                    data = bytes([self.hw_error])[:n]
                else:
                    data = bytes(self.table[addr:addr + n])
                self.reply(p2.status_packet(self.id, err, data))
            else:
                self.reply(p2.status_packet(self.id, 0x02))  # instruction error


class MaestroEmulator(PtyDevice):
    """A Maestro: Set Target / Set Speed / Get Position / Get Errors (compact protocol)."""

    def __init__(self, channel: int = 0, world=None, center_us: float = 1500.0, us_per_deg: float = 10.0,
                 direction: int = 1):
        self.ch = channel
        self.world = world
        self.center, self.k, self.direction = center_us, us_per_deg, direction
        self.target_q = int(center_us * 4)
        self.errors = 0
        super().__init__()

    def handle(self, buf: bytes) -> bytes:
        while buf:
            cmd = buf[0]
            need = {0x84: 4, 0x87: 4, 0x89: 4, 0x90: 2, 0xA1: 1}.get(cmd)
            if need is None:
                buf = buf[1:]
                self.errors |= 1 << 4  # protocol error
                continue
            if len(buf) < need:
                return buf
            pkt, buf = buf[:need], buf[need:]
            self.rx_count += 1
            if cmd == 0x84 and pkt[1] == self.ch:
                self.target_q = pkt[2] | (pkt[3] << 7)
                if self.world is not None:
                    with self.world.lock:
                        self.world.servo_goal_deg = (self.target_q / 4.0 - self.center) / self.k * self.direction
            elif cmd == 0x90:
                q = self.target_q
                if self.world is not None:
                    with self.world.lock:
                        q = int(round((self.center + self.direction * self.world.servo_deg * self.k) * 4))
                self.reply(bytes([q & 0xFF, (q >> 8) & 0xFF]))
            elif cmd == 0xA1:
                e, self.errors = self.errors, 0
                self.reply(bytes([e & 0xFF, (e >> 8) & 0xFF]))
        return buf


class AgileXEmulator:
    """An AgileX base (protocol V2) on a python-can bus, in a thread of this process.

    Follows 0x111 commands only in CAN control mode (after 0x421 = 1), stops by
    itself 500 ms after the last command, answers each command with a motion
    state 0x221 and sends system state 0x211 every 100 ms.
    """

    def __init__(self, interface: str = "virtual", channel: str = "vdock", world=None, contact_frames: bool = True):
        if interface == "udp_multicast":
            raise ValueError("udp_multicast is not allowed: its traffic can leave the machine")
        with resources.files("vdock.data").joinpath("agilex_v2.dbc").open() as fh:
            self.db = cantools.database.load_string(fh.read(), "dbc")
        self.bus = can.Bus(interface=interface, channel=channel)
        self.world = world
        self.mode = 0
        self.v = 0.0
        self.w = 0.0
        self.last_cmd = 0.0
        self.estop = False
        self.silent = False
        self.contact_frames = contact_frames
        self.commands: list[tuple[float, float, float]] = []  # (monotonic time, v m/s, w rad/s)
        self._count = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="agilex-emulator", daemon=True)
        self._thread.start()

    def _send(self, name: str, sig: dict) -> None:
        if self.silent:
            return
        m = self.db.get_message_by_name(name)
        try:
            self.bus.send(can.Message(arbitration_id=m.frame_id, data=m.encode(sig), is_extended_id=False))
        except can.CanError:
            pass

    def _state(self) -> None:
        self._count = (self._count + 1) & 0xFF
        self._send("SystemState", {"vehicle_state": 1 if self.estop else 0, "control_mode": self.mode,
                                   "battery_voltage": 25.2, "error_code": 0, "count": self._count})
        if self.contact_frames and self.world is not None:
            self._send("DockContact", {"contact": int(self.world.contact())})

    def _run(self) -> None:
        next_state = time.monotonic()
        while not self._stop.is_set():
            msg = self.bus.recv(timeout=0.01)
            now = time.monotonic()
            if msg is not None:
                if msg.arbitration_id == 0x421:
                    self.mode = msg.data[0]
                elif msg.arbitration_id == 0x111:
                    d = self.db.decode_message(0x111, msg.data)
                    self.commands.append((now, d["linear_velocity"], d["angular_velocity"]))
                    if self.mode == 1 and not self.estop:
                        self.v, self.w = d["linear_velocity"], d["angular_velocity"]
                        self.last_cmd = now
                    if self.world is not None:
                        self.world.command(100.0 * self.v, self.w)
                    self._send("MotionState", {"linear_velocity": self.v, "angular_velocity": self.w})
            if now - self.last_cmd > 0.5 or self.estop:  # the base's own timeout
                self.v = self.w = 0.0
                if self.world is not None:
                    self.world.command(0.0, 0.0)
            if now >= next_state:
                self._state()
                next_state = now + 0.1

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        self.bus.shutdown()

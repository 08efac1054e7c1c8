"""Emulated devices that speak the real bytes, for tests and hardware-in-the-loop:

- a Dynamixel XL430-W250 (Protocol 2.0, dynamixel_emulator.py) and a Pololu Maestro (here) on the
  far end of a pty;
- an AgileX base on a python-can bus (``virtual`` in tests; agilex_emulator.py).

Each can drive a :class:`World` (the simulated robot) and can be told to
misbehave: stop answering, garble bytes, send bad CRCs, vanish, report an
e-stop, warnings or faults, fall silent.
"""

from __future__ import annotations

from vdock.sim.agilex_emulator import AgileXEmulator
from vdock.sim.dynamixel_emulator import DynamixelEmulator
from vdock.sim.pty_device import PtyDevice

__all__ = ["AgileXEmulator", "DynamixelEmulator", "MaestroEmulator", "PtyDevice"]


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

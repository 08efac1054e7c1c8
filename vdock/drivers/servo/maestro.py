"""Pololu Maestro servo controller, compact protocol (pyserial).

Set Target 0x84 (quarter-microseconds), Set Speed 0x87, Get Position 0x90,
Get Errors 0xA1.  The Maestro reports the pulse it outputs, not a measured
shaft angle: that is what 'read back' means here.
"""

from __future__ import annotations

from typing import Optional

import termios

import serial

from vdock.config import ServoConfig
from vdock.drivers.interfaces import DeviceError
from vdock.drivers.serial_port import SerialServo, open_port

SET_TARGET, SET_SPEED, GET_POSITION, GET_ERRORS = 0x84, 0x87, 0x90, 0xA1
ERROR_BITS = {0: "serial signal error", 1: "serial overrun", 2: "RX buffer full", 3: "serial CRC error",
              4: "serial protocol error", 5: "serial timeout", 6: "script stack error",
              7: "script call stack error", 8: "script program counter error"}


def _v14(v: int) -> bytes:
    return bytes([v & 0x7F, (v >> 7) & 0x7F])


class MaestroServo(SerialServo):
    def __init__(self, cfg: ServoConfig):
        self.cfg = cfg
        self.ch = cfg.id
        self.name = f"servo maestro channel {cfg.id} on {cfg.port}"
        self.port = open_port(self.name, cfg.port, cfg.baudrate, cfg.timeout_s)
        self.last_angle: Optional[float] = None
        try:
            self.check_errors()
            # speed units: 0.25 us per 10 ms
            us_per_s = cfg.speed_deg_s * cfg.maestro_us_per_deg
            self._send(bytes([SET_SPEED, self.ch]) + _v14(max(1, int(round(us_per_s * 4 / 100)))))
        except DeviceError:
            self.port.close()
            raise

    def _send(self, data: bytes) -> None:
        try:
            self.port.write(data)
        except (serial.SerialException, OSError, termios.error) as exc:
            raise DeviceError(self.name, f"serial port failed: {exc}") from None

    def _ask(self, data: bytes, n: int) -> bytes:
        last = "no answer"
        for _ in range(self.cfg.retries + 1):
            try:
                self.port.reset_input_buffer()
                self.port.write(data)
                self.port.timeout = self.cfg.timeout_s
                r = self.port.read(n)
            except (serial.SerialException, OSError, termios.error) as exc:
                raise DeviceError(self.name, f"serial port failed: {exc}") from None
            if len(r) == n:
                return r
            last = f"no answer within {1e3 * self.cfg.timeout_s:.0f} ms" if not r else f"short answer ({len(r)} B)"
        raise DeviceError(self.name, last)

    def check_errors(self) -> None:
        r = self._ask(bytes([GET_ERRORS]), 2)
        err = r[0] | (r[1] << 8)
        if err:
            bits = [t for b, t in ERROR_BITS.items() if err & (1 << b)]
            raise DeviceError(self.name, "controller errors: " + ", ".join(bits))

    def _us(self, eps_deg: float) -> float:
        c = self.cfg
        eps = max(c.min_deg, min(c.max_deg, eps_deg))
        return c.maestro_center_us + c.direction * eps * c.maestro_us_per_deg

    def set_angle_deg(self, angle_deg: float) -> None:
        q = int(round(self._us(angle_deg) * 4))
        self._send(bytes([SET_TARGET, self.ch]) + _v14(q))

    def read_angle_deg(self) -> float:
        r = self._ask(bytes([GET_POSITION, self.ch]), 2)
        us = (r[0] | (r[1] << 8)) / 4.0
        c = self.cfg
        self.last_angle = (us - c.maestro_center_us) / c.maestro_us_per_deg * c.direction
        return self.last_angle

    def describe(self) -> str:
        return f"Maestro channel {self.ch} on {self.cfg.port}{self._at()}"

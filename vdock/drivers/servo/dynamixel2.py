"""Dynamixel X-series servo over Protocol 2.0 (position mode), with pyserial.

Control table (XL430/XM430): torque enable 64, hardware error status 70,
operating mode 11, profile velocity 112, goal position 116, present position
132; 4096 ticks per turn, counter-clockwise positive.

A servo in alarm (a hardware error cleared its torque; only REBOOT recovers it)
is rebooted at start when ``servo.reboot_on_error`` allows it, else reported.
The port's read timeout is set once (a short poll); each answer is awaited
until its own deadline without reconfiguring the port (pyserial's timeout
setter is a tcsetattr on every call).
"""

from __future__ import annotations

import time
from typing import Optional

import termios

import serial

from vdock.config import ServoConfig
from vdock.drivers.interfaces import DeviceError
from vdock.drivers.serial_port import SerialServo, open_port
from vdock.drivers.servo import protocol2 as p2

TORQUE_ENABLE, HW_ERROR, OPERATING_MODE, PROFILE_VELOCITY = 64, 70, 11, 112
GOAL_POSITION, PRESENT_POSITION = 116, 132
POSITION_MODE = 3
DEG_PER_TICK = 360.0 / 4096
HW_ERROR_BITS = {0: "input voltage", 2: "overheating", 3: "motor encoder", 4: "electrical shock", 5: "overload"}
POLL_S = 0.005  # the port's read timeout: how late past its deadline an absent answer is noticed
REBOOT_WAIT_S = 1.0  # a rebooting servo answers a ping within this
MODELS = {1060: "XL430-W250", 1020: "XM430-W350", 1030: "XM430-W210", 1120: "XM540-W270", 1000: "XH430-W350"}


class ServoAlarm(DeviceError):
    """The servo's status has the Alert bit: a hardware error, torque off until a reboot."""


class Dynamixel2Servo(SerialServo):
    def __init__(self, cfg: ServoConfig):
        self.cfg = cfg
        self.name = f"servo dynamixel2 id {cfg.id} on {cfg.port}"
        self.port = open_port(self.name, cfg.port, cfg.baudrate, cfg.timeout_s, min(POLL_S, cfg.timeout_s))
        self._rx = b""
        self.model: Optional[str] = None
        self.last_angle: Optional[float] = None
        self.recovered = ""  # what a reboot at start recovered from
        try:
            self._setup()
        except DeviceError:
            self.port.close()
            raise

    # ------------------------------------------------------------------ transport
    def _transact(self, inst: int, params: bytes = b"", allow_alert: bool = False) -> p2.Status:
        pkt = p2.packet(self.cfg.id, inst, params)
        last = "no answer"
        for _ in range(self.cfg.retries + 1):
            try:
                self.port.reset_input_buffer()
                self._rx = b""
                self.port.write(pkt)
                st = self._read_status(time.monotonic() + self.cfg.timeout_s)
            except p2.PacketError as exc:
                last = str(exc)
                continue
            except (serial.SerialException, OSError, termios.error) as exc:
                raise DeviceError(self.name, f"serial port failed: {exc}") from None
            if st is None:
                last = f"no answer within {1e3 * self.cfg.timeout_s:.0f} ms"
                continue
            if st.dxl_id != self.cfg.id:
                last = f"answer from id {st.dxl_id}"
                continue
            if st.error & 0x7F:
                raise DeviceError(self.name, f"status error: {st.error_text()}")
            if st.alert and not allow_alert:
                raise ServoAlarm(self.name, f"hardware alert: {self._hw_error_text()}")
            return st
        raise DeviceError(self.name, last)

    def _read_status(self, deadline: float) -> Optional[p2.Status]:
        while True:
            st, self._rx = p2.parse_status(self._rx)
            if st is not None:
                return st
            if time.monotonic() >= deadline:
                return None
            chunk = self.port.read(max(1, self.port.in_waiting))
            if chunk:
                self._rx += chunk

    def _hw_error_text(self) -> str:
        try:
            pkt = p2.packet(self.cfg.id, p2.READ, p2.u16(HW_ERROR) + p2.u16(1))
            self.port.write(pkt)
            st = self._read_status(time.monotonic() + self.cfg.timeout_s)
            if st is None or not st.params:
                return "unknown (no answer to Hardware Error Status)"
            bits = [t for b, t in HW_ERROR_BITS.items() if st.params[0] & (1 << b)]
            return ", ".join(bits) or f"0x{st.params[0]:02x}"
        except (serial.SerialException, OSError, termios.error, p2.PacketError):
            return "unknown"

    def _write(self, addr: int, data: bytes) -> None:
        self._transact(p2.WRITE, p2.u16(addr) + data)

    def _read(self, addr: int, n: int) -> bytes:
        st = self._transact(p2.READ, p2.u16(addr) + p2.u16(n))
        if len(st.params) != n:
            raise DeviceError(self.name, f"read {addr}: expected {n} bytes, got {len(st.params)}")
        return st.params

    # ------------------------------------------------------------------ setup and use
    def _setup(self) -> None:
        st = self._transact(p2.PING, allow_alert=True)
        if st.alert:
            st = self._recover()
        if len(st.params) >= 2:
            num = st.params[0] | (st.params[1] << 8)
            self.model = MODELS.get(num, f"model {num}")
        self._write(TORQUE_ENABLE, b"\x00")  # EEPROM (operating mode) is writable only without torque
        self._write(OPERATING_MODE, bytes([POSITION_MODE]))
        rpm = self.cfg.speed_deg_s / 6.0
        self._write(PROFILE_VELOCITY, p2.u32(max(1, int(round(rpm / 0.229)))))
        self._write(TORQUE_ENABLE, b"\x01")

    def _recover(self) -> p2.Status:
        """A servo in alarm: reboot it if the config allows, else say what to do."""
        what = self._hw_error_text()
        if not self.cfg.reboot_on_error:
            raise ServoAlarm(self.name, f"in alarm ({what}), torque off: power-cycle it, or set "
                                        f"servo.reboot_on_error: true to reboot it at start")
        self._transact(p2.REBOOT, allow_alert=True)
        t_end = time.monotonic() + REBOOT_WAIT_S
        while True:
            try:
                st = self._transact(p2.PING)
                break
            except ServoAlarm:
                raise ServoAlarm(self.name, f"still in alarm after a reboot ({self._hw_error_text()})") from None
            except DeviceError:
                if time.monotonic() > t_end:
                    raise DeviceError(self.name, f"no answer within {REBOOT_WAIT_S:.1f} s of a reboot") from None
        self.recovered = f"rebooted out of alarm ({what})"
        return st

    def _to_ticks(self, eps_deg: float) -> int:
        c = self.cfg
        eps = max(c.min_deg, min(c.max_deg, eps_deg))
        return int(round((c.zero_offset_deg + c.direction * eps) / DEG_PER_TICK))

    def _to_eps(self, ticks: int) -> float:
        c = self.cfg
        return (ticks * DEG_PER_TICK - c.zero_offset_deg) * c.direction

    def set_angle_deg(self, angle_deg: float) -> None:
        self._write(GOAL_POSITION, p2.u32(self._to_ticks(angle_deg)))

    def read_angle_deg(self) -> float:
        self.last_angle = self._to_eps(p2.s32(self._read(PRESENT_POSITION, 4)))
        return self.last_angle

    def describe(self) -> str:
        note = f"; {self.recovered}" if self.recovered else ""
        return f"{self.model or 'Dynamixel'} id {self.cfg.id} on {self.cfg.port}{self._at()}{note}"

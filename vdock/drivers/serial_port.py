"""Opening a serial port with a clear error (pyserial)."""

from __future__ import annotations

import serial

from vdock.drivers.interfaces import DeviceError


def open_port(device: str, port: str, baudrate: int, timeout_s: float) -> serial.Serial:
    try:
        return serial.serial_for_url(port, baudrate=baudrate, timeout=timeout_s, write_timeout=timeout_s)
    except (serial.SerialException, ValueError, OSError) as exc:
        raise DeviceError(device, f"cannot open {port}: {exc}") from None

"""Opening a serial port with a clear error (pyserial)."""

from __future__ import annotations

from typing import Optional

import serial

from vdock.drivers.interfaces import DeviceError, PanServo


# pyserial (3.5, POSIX) raises "Write timeout" when the timeout has passed by the time a write
# returns, even with every byte written: a process that waited 30 ms for the interpreter after
# its write (a loaded machine) took a servo for failed.  A write that really hangs (a stuck
# adapter) still ends; the base's own deadline stops it meanwhile.
WRITE_TIMEOUT_MIN_S = 0.5


def open_port(device: str, port: str, baudrate: int, timeout_s: float,
              read_timeout_s: Optional[float] = None) -> serial.Serial:
    """``timeout_s`` for reads (unless ``read_timeout_s`` is given) and for writes, at least
    ``WRITE_TIMEOUT_MIN_S``."""
    read_timeout = timeout_s if read_timeout_s is None else read_timeout_s
    try:
        return serial.serial_for_url(port, baudrate=baudrate, timeout=read_timeout,
                                     write_timeout=max(WRITE_TIMEOUT_MIN_S, timeout_s))
    except (serial.SerialException, ValueError, OSError) as exc:
        raise DeviceError(device, f"cannot open {port}: {exc}") from None


class SerialServo(PanServo):
    """What serial pan servos share: hold at the last angle read, close the port quietly."""

    port: serial.Serial
    last_angle: Optional[float] = None

    def hold(self) -> None:
        try:
            if self.last_angle is not None:
                self.set_angle_deg(self.last_angle)
        except DeviceError:
            pass

    def _at(self) -> str:
        return f", at {self.last_angle:+.1f} deg" if self.last_angle is not None else ""

    def close(self) -> None:
        try:
            self.port.close()
        except Exception:  # noqa: BLE001 - closing a vanished port
            pass

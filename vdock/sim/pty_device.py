"""A fake serial device: a thread serving the master side of a pty, for pyserial on the slave side."""

from __future__ import annotations

import os
import select
import threading
import tty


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

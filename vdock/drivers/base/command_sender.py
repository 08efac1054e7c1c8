"""The periodic motion command, with a deadline: a stalled control loop stops the base.

A base like AgileX's stops by itself only when commands stop arriving (500 ms).  A periodic task
that re-sends the last command forever (python-can's, in the kernel on socketcan) defeats that: a
hung loop keeps the base driving.  Here a thread of this process sends the frame every period;
when ``update()`` has been quiet for ``deadline_s`` the frame becomes the zero command, and after
``zero_hold_s`` of zeros sending stops (then the base's own timeout holds it too).  The next
``update()`` resumes.  If the whole process freezes, nothing is sent and the base times out.
"""

from __future__ import annotations

import threading
import time
from typing import Callable, Optional

import can


class CommandSender:
    def __init__(self, bus: can.BusABC, zero: can.Message, period_s: float, deadline_s: float,
                 zero_hold_s: float, on_error: Optional[Callable[[Exception], None]] = None):
        self.bus, self.zero = bus, zero
        self.period_s, self.deadline_s, self.zero_hold_s = period_s, deadline_s, zero_hold_s
        self.on_error = on_error
        self._lock = threading.Lock()
        self._msg = zero
        self._last_update = time.monotonic()
        self.expired_at: Optional[float] = None  # when the deadline last zeroed the command
        self.sent = 0
        self.expiries = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="vdock-base-cmd", daemon=True)
        self._thread.start()

    def update(self, msg: can.Message) -> None:
        """A fresh command from the loop: sent at once and every period on; the deadline restarts.

        The immediate and the periodic sends share one lock, so an older command can never
        follow a newer one onto the bus (raises can.CanError when the immediate send fails).
        """
        with self._lock:
            self._msg = msg
            self._last_update = time.monotonic()
            self.expired_at = None
            self.bus.send(msg)

    @property
    def sending(self) -> bool:
        with self._lock:
            return self._due(time.monotonic()) is not None

    def _due(self, now: float) -> Optional[can.Message]:
        """What to send now (under the lock): the command, the zero command, or nothing."""
        quiet = now - self._last_update
        if quiet <= self.deadline_s:
            return self._msg
        if self.expired_at is None:
            self.expired_at = self._last_update + self.deadline_s
            self.expiries += 1
        return self.zero if quiet <= self.deadline_s + self.zero_hold_s else None

    def _run(self) -> None:
        due = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            try:
                with self._lock:
                    msg = self._due(now)
                    if msg is not None:
                        self.bus.send(msg)
                        self.sent += 1
            except can.CanError as exc:
                if self.on_error is not None:
                    self.on_error(exc)
            due += self.period_s
            if due < now:  # fell behind (a descheduled thread): do not burst to catch up
                due = now + self.period_s
            self._stop.wait(max(0.0, due - time.monotonic()))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)

"""An emulated AgileX base (protocol V2) on a python-can bus, in a thread of this process.

What a real Scout/Tracer/Hunter does and the driver must cope with (shared/design/protocols.md):

- it powers up in **standby** and obeys 0x111 only in CAN mode (after 0x421 = 1); a switched-on
  RC transmitter (``rc_on``) has priority: mode 3 is reported and CAN commands are ignored;
- 0x221 motion state and 0x311 odometry every 20 ms, 0x211 system state every ``state_period_s``
  (100 ms Scout, 20 ms Tracer), whether or not commands arrive;
- it stops by itself 500 ms after the last 0x111;
- error bits in 0x211 (the model's map, agilex_errors.py): warnings change nothing, faults stop
  the base and are **latched**: they stay after their cause is gone until 0x441 clears them;
- e-stop (``estop``) reports vehicle state 1 and stops it.

It can drive a :class:`World` (the simulated robot) and fall silent (``silent``).
"""

from __future__ import annotations

import threading
import time
from importlib import resources
from typing import Optional

import can
import cantools

from vdock.drivers.base import agilex_errors as agx

COMMAND_TIMEOUT_S = 0.5


class AgileXEmulator:
    def __init__(self, interface: str = "virtual", channel: str = "vdock", world=None, contact_frames: bool = True,
                 model: str = "scout", state_period_s: float = 0.1, motion_period_s: float = 0.02,
                 track_m: float = 0.5):
        if interface == "udp_multicast":
            raise ValueError("udp_multicast is not allowed: its traffic can leave the machine")
        with resources.files("vdock.data").joinpath("agilex_v2.dbc").open() as fh:
            self.db = cantools.database.load_string(fh.read(), "dbc")
        self.bus = can.Bus(interface=interface, channel=channel)
        self.world, self.model = world, model
        self.state_period_s, self.motion_period_s, self.track_m = state_period_s, motion_period_s, track_m
        self.mode = 0  # standby at power-up
        self.rc_on = False  # an RC transmitter switched on: it has priority over CAN
        self.accept_mode_set = True  # False: a base that stays in standby whatever 0x421 says
        self.estop = False
        self.silent = False
        self.contact_frames = contact_frames
        self.battery_v = 25.2
        self.error_bits = 0  # active causes, warnings and faults
        self.latched = 0  # fault bits kept until 0x441 clears them (after their cause is gone)
        self.v = self.w = 0.0
        self.last_cmd = -1e9
        self.stopped_at: Optional[float] = None  # when v, w last went to zero from moving
        self.stop_cause = ""
        self.odom_left_mm = self.odom_right_mm = 0.0
        self.commands: list[tuple[float, float, float]] = []  # (monotonic time, v m/s, w rad/s) of each 0x111
        self.mode_sets: list[int] = []  # each 0x421's byte 0
        self.clear_codes: list[int] = []  # each 0x441's byte 0
        self.state_times: list[float] = []  # when each 0x211 went out
        self._count = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="agilex-emulator", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ fault injection
    def raise_error(self, mask: int) -> None:
        """An error cause appears: its bits show in 0x211; a fault's bits latch."""
        self.error_bits |= mask
        self.latched |= mask & agx.fault_mask(self.model)

    def end_cause(self, mask: int) -> None:
        """The cause is gone: a warning clears, a latched fault stays until 0x441."""
        self.error_bits &= ~mask

    @property
    def error_code(self) -> int:
        return self.error_bits | self.latched

    @property
    def reported_mode(self) -> int:
        return 3 if self.rc_on else self.mode

    @property
    def obeys(self) -> bool:
        """Whether a 0x111 would move the base now."""
        return (self.reported_mode == agx.CAN_MODE and not self.estop
                and not self.error_code & agx.fault_mask(self.model))

    # ------------------------------------------------------------------ bus
    def _send(self, name: str, sig: dict) -> None:
        if self.silent:
            return
        m = self.db.get_message_by_name(name)
        try:
            self.bus.send(can.Message(arbitration_id=m.frame_id, data=m.encode(sig), is_extended_id=False))
        except can.CanError:
            pass

    def _receive(self, msg: can.Message, now: float) -> None:
        if msg.arbitration_id == 0x421 and msg.data:
            self.mode_sets.append(msg.data[0])
            if self.accept_mode_set and not self.rc_on:
                self.mode = msg.data[0]
        elif msg.arbitration_id == 0x441 and msg.data:
            code = msg.data[0]
            self.clear_codes.append(code)
            if code == agx.CLEAR_ALL[self.model]:
                self.latched &= self.error_bits  # only faults whose cause is gone clear
        elif msg.arbitration_id == 0x111:
            d = self.db.decode_message(0x111, msg.data)
            self.commands.append((now, d["linear_velocity"], d["angular_velocity"]))
            if self.obeys:
                self.v, self.w = d["linear_velocity"], d["angular_velocity"]
                self.last_cmd = now

    def _state(self) -> None:
        self._count = (self._count + 1) & 0xFF
        st = 1 if self.estop else (2 if self.error_code & agx.fault_mask(self.model) else 0)
        self.state_times.append(time.monotonic())
        self._send("SystemState", {"vehicle_state": st, "control_mode": self.reported_mode,
                                   "battery_voltage": self.battery_v, "error_code": self.error_code,
                                   "count": self._count})
        if self.contact_frames and self.world is not None:
            self._send("DockContact", {"contact": int(self.world.contact())})

    def _move(self, now: float, dt: float) -> None:
        timed_out = now - self.last_cmd > COMMAND_TIMEOUT_S
        if (self.v or self.w) and (timed_out or not self.obeys):
            self.v = self.w = 0.0
            self.stopped_at, self.stop_cause = now, "command timeout" if timed_out else "fault"
        half = 1e3 * self.w * self.track_m / 2
        self.odom_left_mm += (1e3 * self.v - half) * dt
        self.odom_right_mm += (1e3 * self.v + half) * dt
        if self.world is not None:
            self.world.command(100.0 * self.v, self.w)

    def _run(self) -> None:
        now = time.monotonic()
        next_state = next_motion = now
        prev = now
        while not self._stop.is_set():
            msg = self.bus.recv(timeout=max(0.0, min(next_motion, next_state) - time.monotonic()))
            now = time.monotonic()
            was_moving = bool(self.v or self.w)
            if msg is not None:
                self._receive(msg, now)
                if was_moving and not (self.v or self.w):
                    self.stopped_at, self.stop_cause = now, "zero command"
            self._move(now, now - prev)
            prev = now
            if now >= next_motion:
                self._send("MotionState", {"linear_velocity": self.v, "angular_velocity": self.w})
                self._send("Odometry", {"left_wheel": int(self.odom_left_mm), "right_wheel": int(self.odom_right_mm)})
                next_motion += self.motion_period_s
                if next_motion < now:
                    next_motion = now + self.motion_period_s
            if now >= next_state:
                self._state()
                next_state += self.state_period_s
                if next_state < now:
                    next_state = now + self.state_period_s

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        self.bus.shutdown()

"""Bases over CAN (python-can), messages defined in a DBC file (cantools).

``DbcBase``: any base described by a user's DBC and a mapping of which
"Message.signal" carries v, w, e-stop and the docking contact.  The motion
command is re-sent every ``command_period_s`` by a :class:`CommandSender`
that zeroes it when ``send()`` has been quiet for ``send_deadline_s`` (a
stalled loop), then stops.  A command beyond the DBC's range of its signal is
a DeviceError (a misconfigured scale), never a silent clamp.

``AgileXBase``: AgileX protocol V2 (Scout, Tracer, Bunker, Hunter) with the DBC
shipped in the package: CAN control mode (0x421, re-sent while 0x211 reports
another mode: standby or RC priority are named faults), motion command 0x111,
motion state 0x221, system state 0x211 (e-stop, per-model warnings and faults,
agilex_errors.py), odometry 0x311, error clearing 0x441 behind
``base.clear_errors``.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from importlib import resources
from typing import Optional

import can
import cantools

from vdock.config import BaseConfig
from vdock.drivers.base import agilex_errors as agx
from vdock.drivers.base.command_sender import CommandSender
from vdock.drivers.interfaces import Base, BaseFeedback, DeviceError


def _split(ref: str, what: str) -> tuple[str, str]:
    if "." not in ref:
        raise DeviceError("base", f"{what}: expected Message.signal, got {ref!r}")
    m, s = ref.split(".", 1)
    return m, s


def open_bus(cfg: BaseConfig, who: str) -> can.BusABC:
    if cfg.interface == "udp_multicast":
        raise DeviceError(who, "interface udp_multicast sends off this machine; use socketcan, virtual, ...")
    try:
        return can.Bus(interface=cfg.interface, channel=cfg.channel, bitrate=cfg.bitrate)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise DeviceError(who, f"cannot open CAN {cfg.interface}:{cfg.channel}: {exc}") from None


class DbcBase(Base):
    def __init__(self, cfg: BaseConfig, db: Optional[cantools.database.Database] = None, name: str = "dbc"):
        self.cfg = cfg
        self.name = f"base {name} on {cfg.interface}:{cfg.channel}"
        if db is None:
            if not cfg.dbc_file:
                raise DeviceError(self.name, "base.dbc_file is not set")
            try:
                # a DBC whatever its file name (cantools guesses the format from the extension)
                db = cantools.database.load_file(cfg.dbc_file, database_format="dbc")
            except OSError as exc:
                raise DeviceError(self.name, f"base.dbc_file {cfg.dbc_file}: {exc.strerror}") from None
            except Exception as exc:  # noqa: BLE001 - cantools' parsers raise many kinds on a bad file
                raise DeviceError(self.name, f"base.dbc_file {cfg.dbc_file}: not a DBC file "
                                             f"({exc.__class__.__name__})") from None
        self.db = db
        self._map = {}
        for key in ("cmd_v_signal", "cmd_w_signal", "fb_v_signal", "fb_w_signal", "estop_signal", "contact_signal"):
            ref = getattr(cfg, key) or self._default(key)
            if ref and ref != "none":  # "none": this base has no such signal
                m, s = _split(ref, f"base.{key}")
                try:
                    msg = db.get_message_by_name(m)
                except KeyError:
                    raise DeviceError(self.name, f"base.{key}: no message {m!r} in the DBC") from None
                if s not in [sg.name for sg in msg.signals]:
                    raise DeviceError(self.name, f"base.{key}: message {m} has no signal {s!r}")
                self._map[key] = (msg, s)
        for need in ("cmd_v_signal", "cmd_w_signal"):
            if need not in self._map:
                raise DeviceError(self.name, f"base.{need} is not set")
        self._cmd_msg = self._map["cmd_v_signal"][0]
        self._lock = threading.Lock()
        self._fb = BaseFeedback()
        self._last_rx = 0.0
        self.rx_count = 0
        self._tx_error = ""
        self.bus = open_bus(cfg, self.name)
        self.sender: Optional[CommandSender] = None
        self._notifier = can.Notifier(self.bus, [self._on_message], timeout=0.05)
        try:
            self._enable()
            self.sender = CommandSender(self.bus, self._frame(0.0, 0.0), cfg.command_period_s, cfg.send_deadline_s,
                                        cfg.zero_hold_s, self._on_tx_error)
        except can.CanError as exc:
            self.close()
            raise DeviceError(self.name, f"cannot send: {exc}") from None

    @staticmethod
    def _default(key: str) -> str:
        return ""

    def _enable(self) -> None:
        pass

    # ------------------------------------------------------------------ tx
    def _frame(self, v_cm_s: float, w_rad_s: float) -> can.Message:
        sig = {s.name: 0 for s in self._cmd_msg.signals}
        for key, value, scale_key in (("cmd_v_signal", v_cm_s, "v_scale_cm_s"), ("cmd_w_signal", w_rad_s, "w_scale_rad_s")):
            name = self._map[key][1]
            sig[name] = value / getattr(self.cfg, scale_key)
            self._check_range(self._cmd_msg.get_signal_by_name(name), sig[name], value, scale_key)
        try:
            data = self._cmd_msg.encode(sig, scaling=True, strict=False)
        except (OverflowError, cantools.database.EncodeError) as exc:  # beyond the raw field
            raise DeviceError(self.name, f"cannot encode the command: {exc}; check base.v_scale_cm_s "
                                         f"and base.w_scale_rad_s") from None
        return can.Message(arbitration_id=self._cmd_msg.frame_id, data=data, is_extended_id=False)

    def _check_range(self, signal, physical: float, value: float, scale_key: str) -> None:
        lo, hi = signal.minimum, signal.maximum
        if (lo is not None and physical < lo) or (hi is not None and physical > hi):
            raise DeviceError(self.name, f"command {value:g} gives {self._cmd_msg.name}.{signal.name} = {physical:g}, "
                                         f"beyond the DBC's range [{lo:g}, {hi:g}]; check base.{scale_key}")

    def _on_tx_error(self, exc: Exception) -> None:
        self._tx_error = str(exc)

    def send(self, v_cm_s: float, w_rad_s: float) -> None:
        msg = self._frame(v_cm_s, w_rad_s)
        if self._tx_error:
            err, self._tx_error = self._tx_error, ""
            raise DeviceError(self.name, f"periodic send failed: {err}")
        try:
            if self.sender is not None:
                self.sender.update(msg)  # sends it at once, not at the next period
            else:
                self.bus.send(msg)
        except can.CanError as exc:
            raise DeviceError(self.name, f"send failed: {exc}") from None

    def _send_frame(self, name: str, signals: dict) -> None:
        """One frame of the DBC's ``name`` now (from any thread; a failure is only recorded)."""
        m = self.db.get_message_by_name(name)
        try:
            self.bus.send(can.Message(arbitration_id=m.frame_id, data=m.encode(signals), is_extended_id=False))
        except can.CanError as exc:
            self._tx_error = str(exc)

    # ------------------------------------------------------------------ rx
    def _on_message(self, msg: can.Message) -> None:
        try:
            dec = self.db.decode_message(msg.arbitration_id, msg.data, decode_choices=False)
        except (KeyError, ValueError, cantools.database.DecodeError):
            return
        name = self.db.get_message_by_frame_id(msg.arbitration_id).name
        with self._lock:
            fb = self._fb
            hit = False
            for key, (m, s) in self._map.items():
                if m.name != name or s not in dec:
                    continue
                hit = True
                val = dec[s]
                if key == "fb_v_signal":
                    fb.v_cm_s = float(val) * self.cfg.v_scale_cm_s
                elif key == "fb_w_signal":
                    fb.w_rad_s = float(val) * self.cfg.w_scale_rad_s
                elif key == "estop_signal":
                    fb.estop = bool(val)
                elif key == "contact_signal":
                    fb.contact = bool(val)
            hit = self._extra(name, dec, fb) or hit
            if hit:
                fb.seq += 1
                self._last_rx = time.monotonic()
                self.rx_count += 1

    def _extra(self, name: str, dec: dict, fb: BaseFeedback) -> bool:
        return False

    def feedback(self) -> BaseFeedback:
        with self._lock:
            return dataclasses.replace(self._fb)

    def describe(self) -> str:
        f = self.feedback()
        warn = f"; warning {f.warning}" if f.warning else ""
        return f"{self.name}: {state_text(f)}{warn}, v {f.v_cm_s:+.1f} cm/s, w {f.w_rad_s:+.3f} rad/s"

    def close(self) -> None:
        try:
            if self.sender is not None:
                self.sender.update(self._frame(0.0, 0.0))
                self.sender.close()
        except Exception:  # noqa: BLE001 - closing a broken bus
            pass
        try:
            self._notifier.stop()
        except Exception:  # noqa: BLE001
            pass
        try:
            self.bus.shutdown()
        except Exception:  # noqa: BLE001
            pass


def state_text(f: BaseFeedback) -> str:
    """"E-STOP", "fault ..." or "normal": what a status line says of the base."""
    return "E-STOP" if f.estop else (f"fault {f.fault}" if f.fault else "normal")


class AgileXBase(DbcBase):
    MODE_RESEND_S = 0.1  # re-send 0x421 at most this often while another mode is reported
    CLEAR_EVERY_S = 1.0  # with base.clear_errors: 0x441 at most this often while a fault is reported
    MODE_WAIT_S = 0.3  # at start: wait this long for 0x211 to confirm CAN mode

    def __init__(self, cfg: BaseConfig):
        with resources.files("vdock.data").joinpath("agilex_v2.dbc").open() as fh:
            db = cantools.database.load_string(fh.read(), "dbc")
        self.control_mode: Optional[int] = None
        self.battery_v: Optional[float] = None
        self.error_code = 0
        self.mode_requests = 0  # 0x421 frames sent
        self.clears = 0  # 0x441 frames sent
        self._last_mode_req = self._last_clear = -1e9
        super().__init__(cfg, db, "agilex")

    @staticmethod
    def _default(key: str) -> str:
        return {"cmd_v_signal": "MotionCommand.linear_velocity", "cmd_w_signal": "MotionCommand.angular_velocity",
                "fb_v_signal": "MotionState.linear_velocity", "fb_w_signal": "MotionState.angular_velocity",
                "contact_signal": "DockContact.contact"}.get(key, "")

    def _request_can_mode(self) -> None:
        self._last_mode_req = time.monotonic()
        self.mode_requests += 1
        self._send_frame("ControlModeSet", {"control_mode": agx.CAN_MODE})

    def _enable(self) -> None:
        """Ask for CAN mode and wait briefly for 0x211 to confirm it (if not, feedback names the mode)."""
        self._request_can_mode()
        t_end = time.monotonic() + self.MODE_WAIT_S
        while time.monotonic() < t_end and self.control_mode != agx.CAN_MODE:
            time.sleep(0.005)

    def _extra(self, name: str, dec: dict, fb: BaseFeedback) -> bool:
        if name == "SystemState":
            self._system_state(dec, fb)
            return True
        if name == "Odometry":
            fb.odom_left_mm, fb.odom_right_mm = int(dec["left_wheel"]), int(dec["right_wheel"])
            return True
        return False

    def _system_state(self, dec: dict, fb: BaseFeedback) -> None:
        st, mode, code = int(dec["vehicle_state"]), int(dec["control_mode"]), int(dec.get("error_code", 0))
        self.control_mode, self.error_code, self.battery_v = mode, code, float(dec["battery_voltage"])
        errors = agx.decode_errors(self.cfg.model, code)
        faults = [agx.VEHICLE_STATES.get(st, f"vehicle state {st}")] if st > 1 else []
        faults += [agx.mode_fault(mode)] if mode != agx.CAN_MODE else []
        faults += errors.faults
        fb.estop = st == 1
        fb.fault = "; ".join(f for f in faults if f)
        fb.warning = "; ".join(errors.warnings)
        now = time.monotonic()
        if mode != agx.CAN_MODE and now - self._last_mode_req >= self.MODE_RESEND_S:
            self._request_can_mode()
        if self.cfg.clear_errors and (errors.faults or st == 2) and now - self._last_clear >= self.CLEAR_EVERY_S:
            self._last_clear = now
            self.clears += 1
            self._send_frame("ErrorClear", {"clear_code": agx.CLEAR_ALL[self.cfg.model]})

    def describe(self) -> str:
        extra = f", battery {self.battery_v:.1f} V" if self.battery_v is not None else ""
        return super().describe() + extra

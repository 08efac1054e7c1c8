"""Bases over CAN (python-can), messages defined in a DBC file (cantools).

``DbcBase``: any base described by a user's DBC and a mapping of which
"Message.signal" carries v, w, e-stop and the docking contact.  ``AgileXBase``:
AgileX protocol V2 (Scout, Tracer, Bunker) with the DBC shipped in the
package: CAN control mode (0x421), motion command 0x111 sent periodically at
50 Hz (the base stops by itself 500 ms after the last one), motion state 0x221,
system state 0x211 (e-stop, faults), odometry 0x311.
"""

from __future__ import annotations

import threading
import time
from importlib import resources
from typing import Optional

import can
import cantools

from vdock.config import BaseConfig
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
        self.bus = open_bus(cfg, self.name)
        self._task = None
        self._notifier = can.Notifier(self.bus, [self._on_message], timeout=0.05)
        try:
            self._enable()
            self._task = self.bus.send_periodic(self._frame(0.0, 0.0), cfg.command_period_s)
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
        sig[self._map["cmd_v_signal"][1]] = v_cm_s / self.cfg.v_scale_cm_s
        sig[self._map["cmd_w_signal"][1]] = w_rad_s / self.cfg.w_scale_rad_s
        data = self._cmd_msg.encode(sig, scaling=True, strict=False)
        return can.Message(arbitration_id=self._cmd_msg.frame_id, data=data, is_extended_id=False)

    def send(self, v_cm_s: float, w_rad_s: float) -> None:
        msg = self._frame(v_cm_s, w_rad_s)
        try:
            if self._task is not None:
                self._task.modify_data(msg)
            self.bus.send(msg)  # at once, not at the next period
        except can.CanError as exc:
            raise DeviceError(self.name, f"send failed: {exc}") from None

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
            f = self._fb
            return BaseFeedback(f.v_cm_s, f.w_rad_s, f.estop, f.fault, f.contact, f.seq, f.odom_left_mm,
                                f.odom_right_mm)

    def describe(self) -> str:
        f = self.feedback()
        state = "E-STOP" if f.estop else (f"fault {f.fault}" if f.fault else "normal")
        return f"{self.name}: {state}, v {f.v_cm_s:+.1f} cm/s, w {f.w_rad_s:+.3f} rad/s"

    def close(self) -> None:
        try:
            if self._task is not None:
                self._task.modify_data(self._frame(0.0, 0.0))
                self.bus.send(self._frame(0.0, 0.0))
                self._task.stop()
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


AGILEX_STATES = {0: "", 1: "e-stop", 2: "exception"}


class AgileXBase(DbcBase):
    def __init__(self, cfg: BaseConfig):
        with resources.files("vdock.data").joinpath("agilex_v2.dbc").open() as fh:
            db = cantools.database.load_string(fh.read(), "dbc")
        super().__init__(cfg, db, "agilex")

    @staticmethod
    def _default(key: str) -> str:
        return {"cmd_v_signal": "MotionCommand.linear_velocity", "cmd_w_signal": "MotionCommand.angular_velocity",
                "fb_v_signal": "MotionState.linear_velocity", "fb_w_signal": "MotionState.angular_velocity",
                "contact_signal": "DockContact.contact"}.get(key, "")

    def _enable(self) -> None:
        m = self.db.get_message_by_name("ControlModeSet")
        self.bus.send(can.Message(arbitration_id=m.frame_id, data=m.encode({"control_mode": 1}),
                                  is_extended_id=False))

    def _extra(self, name: str, dec: dict, fb: BaseFeedback) -> bool:
        if name == "SystemState":
            st = int(dec["vehicle_state"])
            fb.estop = st == 1
            code = int(dec.get("error_code", 0))
            fb.fault = AGILEX_STATES.get(st, f"state {st}") if st != 1 else ""
            if code and not fb.fault:
                fb.fault = f"error code 0x{code:04x}"
            return True
        if name == "Odometry":
            fb.odom_left_mm, fb.odom_right_mm = int(dec["left_wheel"]), int(dec["right_wheel"])
            return True
        return False

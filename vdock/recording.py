"""Replay a recording: re-run vision and control on its frames and report every difference
from what was recorded (a regression test made from field data).

Recordings are MCAP files (``--record F.mcap``, written by ``vdock.telemetry``).
The older recording folder is still read: ``frames.mkv`` (FFV1, lossless),
``cycles.csv`` (per cycle: time step, the servo angle read back, the camera
turn rate, the contact signal, the features and decisions) and ``config.yaml``.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator, Optional

import cv2
import numpy as np

from vdock import config as config_mod
from vdock.config import Config
from vdock.control.decision import DecisionMaker
from vdock.control.supervisor import DockingSupervisor
from vdock.errors import InputError
from vdock.runlog import read_rows
from vdock.vision.pipeline import VisionPipeline

REC_FIELDS = ("cycle", "t_s", "dt_s", "servo_deg", "cam_rate_rad_s", "contact", "reset", "state", "B_f", "u_L", "u_B",
              "u_R", "dl", "v_cmd_cm_s", "w_cmd_rad_s", "servo_cmd_deg")  # an old folder's cycles.csv
FEATURES = ("u_L", "u_B", "u_R", "dl")
COMMANDS = ("v_cmd_cm_s", "w_cmd_rad_s", "servo_cmd_deg")


@dataclass
class ReplayReport:
    cycles: int = 0
    feature_diffs: int = 0
    decision_diffs: int = 0
    first_diff: Optional[int] = None
    max_du_B_px: float = 0.0
    max_ddl_px: float = 0.0
    examples: list = field(default_factory=list)  # text of the first differences

    @property
    def identical(self) -> bool:
        return self.feature_diffs == 0 and self.decision_diffs == 0


def _num(x) -> Optional[float]:
    return None if x is None or x == "" else float(x)


OPTIONAL = ("reset", *FEATURES)  # may be empty (a feature not seen); "reset" is absent in older recordings
TEXT = ("state",)


def read_cycles(path: Path) -> list[dict]:
    """The cycles of a recording's log, each checked: every column there, every number a finite
    number; a log without cycles, truncated or edited by hand is refused naming the line."""
    try:
        with open(path, newline="") as fh:
            header = next(csv.reader(fh), None)
        rows = read_rows(path)
    except (OSError, UnicodeDecodeError, ValueError, csv.Error) as exc:
        raise InputError(f"{path}: unreadable ({exc.__class__.__name__})") from None
    missing = [f for f in REC_FIELDS if f != "reset" and f not in (header or [])]
    if missing:
        raise InputError(f"{path}: not a cycles log: no column {', '.join(missing)}")
    if not rows:
        raise InputError(f"{path}: no cycles in it (only the header): nothing to replay")
    for i, row in enumerate(rows):
        for name in REC_FIELDS:
            v = row.get(name)
            if name in TEXT or (v is None and name in OPTIONAL):
                continue
            if not isinstance(v, float) or not math.isfinite(v):
                why = "missing (truncated?)" if v is None else f"not a finite number: {v!r}"
                raise InputError(f"{path}: line {i + 2}: {name} {why}")
    return rows


@dataclass
class Opened:
    """A recording being read: its config, (frame, row) per cycle, what decided, how to close it."""

    config: Config
    frames: Iterator[tuple[np.ndarray, dict]]
    close: Callable[[], None]
    control: str = "supervisor"  # or "algorithm1": vdock video's open loop


class _OpenLoop:
    """``vdock video``'s control for replay: Algorithm 1 alone, no supervisor."""

    def __init__(self, cfg: Config):
        self.dm = DecisionMaker(cfg)

    def step(self, f, servo_deg: float, dt: float, contact: bool = False):
        return self.dm.step(f, servo_deg, dt)

    @property
    def label(self) -> str:
        return self.dm.state.label


def _folder(d: Path) -> Opened:
    """The old recording folder."""
    for need in ("frames.mkv", "cycles.csv"):
        if not (d / need).exists():
            raise InputError(f"{d}: not a recording (no {need})")
    cfg = config_mod.load(d / "config.yaml") if (d / "config.yaml").exists() else Config()
    rows = read_cycles(d / "cycles.csv")
    cap = cv2.VideoCapture(str(d / "frames.mkv"))
    if not cap.isOpened():
        raise InputError(f"{d / 'frames.mkv'}: not a readable video")

    def frames() -> Iterator[tuple[np.ndarray, dict]]:
        for k, row in enumerate(rows):
            ok, img = cap.read()
            if not ok:
                raise InputError(f"{d / 'frames.mkv'}: ends at frame {k}, the log has {len(rows)} cycles")
            yield img, row

    return Opened(cfg, frames(), cap.release)


def open_recording(path: str | Path) -> Opened:
    """A recording: an MCAP file, or an old folder."""
    p = Path(path)
    if p.is_dir():
        return _folder(p)
    from vdock.telemetry.mcap_read import McapRecording

    rec = McapRecording(p)
    return Opened(rec.config, rec.frames(), rec.close, rec.control)


def replay(path: str | Path, cfg: Optional[Config] = None, tol: float = 1e-4) -> ReplayReport:
    rec = open_recording(path)
    cfg = cfg if cfg is not None else rec.config
    pipe = VisionPipeline(cfg)
    sup = _OpenLoop(cfg) if rec.control == "algorithm1" else DockingSupervisor(cfg)
    rep = ReplayReport()
    try:
        for img, row in rec.frames:
            _compare(rep, row, img, pipe, sup, tol)
    finally:
        rec.close()
    return rep


def _compare(rep: ReplayReport, row: dict, img: np.ndarray, pipe: VisionPipeline, sup, tol: float) -> None:
    """One recorded cycle re-run; its differences counted into ``rep``."""
    dt, servo, rate = float(row["dt_s"]), float(row["servo_deg"]), float(row["cam_rate_rad_s"])
    if row.get("reset"):
        pipe.tracker.reset()  # the loop resumed after a fault
    feats, _ = pipe.process(img, dt, rate)
    cmd = sup.step(feats, servo, dt, bool(row["contact"]))
    k = rep.cycles
    rep.cycles += 1
    fd = []
    if int(row["B_f"]) != int(feats.B_f):
        fd.append(f"B_f {int(row['B_f'])} -> {int(feats.B_f)}")
    for name in FEATURES:
        a, b = _num(row[name]), getattr(feats, name)
        if (a is None) != (b is None) or (a is not None and abs(a - b) > tol):
            fd.append(f"{name} {a} -> {None if b is None else round(b, 4)}")
            if name == "u_B" and a is not None and b is not None:
                rep.max_du_B_px = max(rep.max_du_B_px, abs(a - b))
            if name == "dl" and a is not None and b is not None:
                rep.max_ddl_px = max(rep.max_ddl_px, abs(a - b))
    dd = []
    if row["state"] != sup.label:
        dd.append(f"state {row['state']} -> {sup.label}")
    for name, val in zip(COMMANDS, (cmd.v_cm_s, cmd.w_rad_s, cmd.servo_deg)):
        if abs(float(row[name]) - val) > tol:
            dd.append(f"{name} {row[name]:.4g} -> {val:.4g}")
    rep.feature_diffs += int(bool(fd))
    rep.decision_diffs += int(bool(dd))
    if (fd or dd) and rep.first_diff is None:
        rep.first_diff = k
    if (fd or dd) and len(rep.examples) < 10:
        rep.examples.append(f"cycle {k} (t={float(row['t_s']):.2f} s): " + "; ".join(fd + dd))

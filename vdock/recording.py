"""Record a docking (frames + the per-cycle inputs and decisions) and replay it.

A recording folder holds ``frames.mkv`` (FFV1, lossless: replay sees the very
pixels the robot saw), ``cycles.csv`` (per cycle: time step, the servo angle
read back, the camera turn rate, the contact signal, and the features and
decisions taken) and ``config.yaml`` (the effective config).  ``replay``
re-runs vision and control on it and reports every difference: a regression
test made from field data.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import cv2
import numpy as np

from vdock import config as config_mod
from vdock.config import Config
from vdock.control.supervisor import DockingSupervisor
from vdock.errors import InputError
from vdock.features import Features
from vdock.runlog import CsvLog, read_rows
from vdock.vision.pipeline import VisionPipeline

REC_FIELDS = ("cycle", "t_s", "dt_s", "servo_deg", "cam_rate_rad_s", "contact", "reset", "state", "B_f", "u_L", "u_B",
              "u_R", "dl", "v_cmd_cm_s", "w_cmd_rad_s", "servo_cmd_deg")
FEATURES = ("u_L", "u_B", "u_R", "dl")
COMMANDS = ("v_cmd_cm_s", "w_cmd_rad_s", "servo_cmd_deg")


class Recorder:
    def __init__(self, folder: str | Path, cfg: Config):
        self.dir = Path(folder)
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"--record {self.dir}: {exc.strerror}") from None
        (self.dir / "config.yaml").write_text(config_mod.dump_yaml(cfg))
        size = (cfg.camera.width_px, cfg.camera.height_px)
        self.video = cv2.VideoWriter(str(self.dir / "frames.mkv"), cv2.VideoWriter_fourcc(*"FFV1"),
                                     max(1.0, cfg.runtime.rate_hz), size)
        if not self.video.isOpened():
            raise InputError(f"--record {self.dir}: cannot write an FFV1 video")
        self.log = CsvLog(self.dir / "cycles.csv", REC_FIELDS, digits=17)  # exact: replay compares
        self.n = 0

    def add(self, image: np.ndarray, t_s: float, dt_s: float, servo_deg: float, cam_rate: float, contact: bool,
            state: str, f: Features, v: float, w: float, servo_cmd: float, reset: bool = False) -> None:
        self.video.write(image)
        r = lambda x: None if x is None else float(x)  # noqa: E731
        self.log.write({"cycle": self.n, "t_s": t_s, "dt_s": dt_s, "servo_deg": servo_deg,
                        "cam_rate_rad_s": cam_rate, "contact": int(contact), "reset": int(reset), "state": state, "B_f": int(f.B_f),
                        "u_L": r(f.u_L), "u_B": r(f.u_B), "u_R": r(f.u_R), "dl": r(f.dl),
                        "v_cmd_cm_s": v, "w_cmd_rad_s": w, "servo_cmd_deg": servo_cmd})
        self.n += 1

    def close(self) -> None:
        self.video.release()
        self.log.close()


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


def replay(folder: str | Path, cfg: Optional[Config] = None, tol: float = 1e-4) -> ReplayReport:
    d = Path(folder)
    for need in ("frames.mkv", "cycles.csv"):
        if not (d / need).exists():
            raise InputError(f"{d}: not a recording (no {need})")
    if cfg is None:
        cfg = config_mod.load(d / "config.yaml") if (d / "config.yaml").exists() else Config()
    rows = read_cycles(d / "cycles.csv")
    cap = cv2.VideoCapture(str(d / "frames.mkv"))
    if not cap.isOpened():
        raise InputError(f"{d / 'frames.mkv'}: not a readable video")
    pipe, sup = VisionPipeline(cfg), DockingSupervisor(cfg)
    rep = ReplayReport()
    for row in rows:
        ok, img = cap.read()
        if not ok:
            raise InputError(f"{d / 'frames.mkv'}: ends at frame {rep.cycles}, the log has {len(rows)} cycles")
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
    cap.release()
    return rep

"""Run outputs on disk: the per-cycle CSV log and summary.json.

The CSV writer flushes every row, so a run that dies (a fault on the robot, a
kill) keeps everything logged up to that point.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Iterable, Optional, Sequence

from vdock.fileio import atomic_path, atomic_write_text, cannot_write

# the files each kind of run writes in its --out folder (replaced by --force, see vdock.fileio.RunFolder)
RUN_PLOTS = ("trajectory.png", "states.png", "features.png")
EVAL_PLOTS = ("eval_map.png", "eval_errors.png")
SIM_FILES = ("log.csv", "summary.json", *RUN_PLOTS)
RUN_FILES = ("log.csv", "summary.json")
EVAL_FILES = ("report.json", "runs.csv", *EVAL_PLOTS)


class CsvLog:
    """Append-only CSV with a fixed header, flushed per row.  A write that fails (a full disk) is
    one line naming the user's file (:func:`vdock.fileio.cannot_write`); one that fails before
    anything is logged leaves no file."""

    def __init__(self, path: str | Path, fields: Sequence[str], digits: int = 6):
        self.path = Path(path)
        self.digits = digits
        self.fields = list(fields)
        self.rows = 0
        self._failed = False
        try:
            self._fh = open(self.path, "w", newline="")
        except OSError as exc:
            raise cannot_write(self.path, exc) from None
        self._w = csv.DictWriter(self._fh, fieldnames=self.fields, extrasaction="ignore")
        try:
            self._w.writeheader()
            self._fh.flush()
        except OSError as exc:
            self._close_quietly()
            self.path.unlink(missing_ok=True)
            raise cannot_write(self.path, exc) from None

    def write(self, row: dict) -> None:
        try:
            self._w.writerow({k: _fmt(row.get(k), self.digits) for k in self.fields})
            self._fh.flush()
        except OSError as exc:
            self._failed = True
            raise cannot_write(self.path, exc) from None
        self.rows += 1

    def close(self) -> None:
        if self._failed:
            self._close_quietly()
        elif not self._fh.closed:
            try:
                self._fh.close()
            except OSError as exc:
                raise cannot_write(self.path, exc) from None

    def _close_quietly(self) -> None:
        try:
            self._fh.close()
        except OSError:
            pass  # (what could not be flushed was said already)

    def __enter__(self) -> "CsvLog":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self._close_quietly()


def _fmt(v: object, digits: int = 6) -> object:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return v


def write_rows(path: str | Path, rows: Iterable[dict], fields: Sequence[str]) -> None:
    """A whole CSV file at once, atomically (see :func:`vdock.fileio.atomic_path`)."""
    with atomic_path(path) as tmp, CsvLog(tmp, fields) as log:
        for r in rows:
            log.write(r)


def read_rows(path: str | Path) -> list[dict]:
    """Read a log back; numbers become floats, empty cells None."""
    out = []
    with open(path, newline="") as fh:
        for r in csv.DictReader(fh):
            out.append({k: _parse(v) for k, v in r.items() if k is not None})  # None: cells beyond the header
    return out


def _parse(v: Optional[str]) -> object:
    if v is None or v == "":
        return None
    try:
        return float(v)
    except ValueError:
        return v


def json_text(obj: object, indent: Optional[int] = None, separators: Optional[tuple[str, str]] = None) -> str:
    """Strict JSON: a NaN or infinity (which ``json.dumps`` writes as invalid ``NaN``) becomes null."""
    return json.dumps(_finite(obj), indent=indent, separators=separators, allow_nan=False)


def _finite(obj: object) -> object:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def write_json(path: str | Path, obj: object) -> None:
    atomic_write_text(path, json_text(obj, indent=2) + "\n")

"""argparse types for numbers on the command line: finite, in range, with a clear message.

``float("nan")`` and ``float("1e308")`` are floats to Python; to a docking they are
nonsense that ends in a traceback or a NaN in the output.  Every numeric flag
takes one of these, so a bad value is refused by argparse in one line (exit 2).
Likewise every file, folder or address flag takes :data:`path` or :data:`address`:
an empty one (``--out ""``) is refused, not taken as the current folder or ignored.
"""

from __future__ import annotations

import argparse
import math
from typing import Callable, Optional


def _bounds_text(lo: Optional[float], hi: Optional[float], gt: Optional[float]) -> str:
    parts = []
    if gt is not None:
        parts.append(f"> {gt:g}")
    if lo is not None:
        parts.append(f">= {lo:g}")
    if hi is not None:
        parts.append(f"<= {hi:g}")
    return " and ".join(parts)


def _check(value: float, text: str, lo, hi, gt) -> None:
    if (gt is not None and not value > gt) or (lo is not None and value < lo) or (hi is not None and value > hi):
        raise argparse.ArgumentTypeError(f"must be {_bounds_text(lo, hi, gt)}, got {text!r}")


def number(lo: Optional[float] = None, hi: Optional[float] = None, *, gt: Optional[float] = None
           ) -> Callable[[str], float]:
    """A finite float with inclusive bounds ``lo``/``hi`` and a strict lower bound ``gt``."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
        _check(value, text, lo, hi, gt)
        return value

    parse.__name__ = "number"  # argparse names the type in its message
    return parse


def integer(lo: Optional[int] = None, hi: Optional[int] = None) -> Callable[[str], int]:
    """An integer with inclusive bounds."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        _check(value, text, lo, None if hi is None else hi, None)
        return value

    parse.__name__ = "integer"
    return parse


POSITION_LIMIT_CM = 1e5  # 1 km: farther than any camera sees the marker


def triple(text: str) -> tuple[float, float, float]:
    """Parse ``X,Y,HEADING_DEG`` (cm, cm, deg), each finite and of a sane size."""
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected X,Y,HEADING_DEG (cm, cm, deg), got {text!r}")
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected three numbers X,Y,HEADING_DEG, got {text!r}") from None
    if not all(math.isfinite(v) and abs(v) <= POSITION_LIMIT_CM for v in vals):
        raise argparse.ArgumentTypeError(f"values must be finite and within +-{POSITION_LIMIT_CM:g}, got {text!r}")
    return vals  # type: ignore[return-value]


def _nonempty(what: str) -> Callable[[str], str]:
    """A name that must not be empty (or blank): ``--out ""`` is no folder, ``Path("")`` the current one."""

    def parse(text: str) -> str:
        if not text.strip():
            raise argparse.ArgumentTypeError(f"empty {what}")
        return text

    parse.__name__ = what
    return parse


path = _nonempty("path")  # a file or folder given on the command line
address = _nonempty("address")  # HOST:PORT
MAX_SPEED_FACTOR = 100.0  # times real time (--speed, --live-speed): faster is as fast as it can

"""Docking scenarios: a start pose plus timed events (rotate, drag, freeze camera).

Built in: ``sim1`` and ``sim2`` of the paper's Section 4.  A scenario YAML file:

    name: my_run
    start: [300, -230, -90]        # x_cm, y_cm, heading_deg
    servo_deg: 0                   # optional
    events:
      - {t_s: 9.4, rotate_deg: -15}              # kick the heading (clockwise < 0)
      - {t_s: 21.9, drag_to: [120, -160, 0]}     # move the robot to a pose
      - {t_s: 5.0, freeze_camera_s: 1.0}         # camera repeats its last view
      - {t_s: 8.0, fault: "servo overload"}      # a driver fault
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

from vdock import yamlfile
from vdock.argtypes import POSITION_LIMIT_CM
from vdock.errors import InputError


@dataclass
class Event:
    t_s: float
    rotate_deg: Optional[float] = None
    drag_to: Optional[tuple[float, float, float]] = None
    freeze_camera_s: Optional[float] = None
    fault: Optional[str] = None  # a driver fault, reported to the supervisor
    drag_by: Optional[tuple[float, float]] = None  # displace the robot by (dx_cm, dy_cm)

    def describe(self) -> str:
        if self.fault is not None:
            return f"fault: {self.fault}"
        if self.drag_by is not None:
            return "drag by ({:.0f}, {:.0f})".format(*self.drag_by)
        if self.rotate_deg is not None:
            return f"rotate {self.rotate_deg:+.1f} deg"
        if self.drag_to is not None:
            return "drag to ({:.0f}, {:.0f}, {:.0f} deg)".format(*self.drag_to)
        return f"freeze camera {self.freeze_camera_s:.2f} s"


@dataclass
class Scenario:
    name: str
    start: tuple[float, float, float]  # x_cm, y_cm, heading_deg
    servo_deg: float = 0.0
    events: list[Event] = field(default_factory=list)


def builtin(name: str) -> Scenario:
    if name == "sim1":
        return Scenario("sim1", (300.0, -230.0, -90.0))
    if name == "sim2":
        # Section 4.2: a clockwise kick at 9.4 s that keeps B in view, then at
        # 21.9 s (in Around) a drag to a pose from which nothing is seen.
        return Scenario("sim2", (300.0, -230.0, -90.0), 0.0,
                        [Event(9.4, rotate_deg=-15.0), Event(21.9, drag_to=(120.0, -160.0, 0.0))])
    raise InputError(f"scenario: unknown built-in {name!r} (built in: sim1, sim2; or give a YAML file)")


BUILTINS = ("sim1", "sim2")
VALUE_LIMIT = POSITION_LIMIT_CM  # cm, deg and s alike: beyond it a value is a typo
MAX_TEXT = 200  # characters of a name or a fault: it is shown on a line of the report


def _num(v: object, key: str, src: str, lo: float = -VALUE_LIMIT) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise InputError(f"scenario {src}: {key}: expected a number, got {yamlfile.brief(v)}")
    if not (math.isfinite(v) and lo <= v <= VALUE_LIMIT):
        raise InputError(f"scenario {src}: {key}: must be a finite number from {lo:g} to {VALUE_LIMIT:g}, "
                         f"got {yamlfile.brief(v)}")
    return float(v)


def _text(v: object, key: str, src: str) -> str:
    """A free-form text (a name, a fault's words): a string, or a number written as one (as config
    strings); never ``str()`` of a list or mapping (an alias bomb's would be hundreds of MB)."""
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return str(v)
    if not isinstance(v, str):
        got = {type(None): "null", list: "a list", dict: "a mapping"}.get(type(v), type(v).__name__)
        raise InputError(f"scenario {src}: {key}: expected a string, got {got}")
    if len(v) > MAX_TEXT:
        raise InputError(f"scenario {src}: {key}: {len(v)} characters, more than {MAX_TEXT}")
    return v


def _triple(v: object, key: str, src: str) -> tuple[float, float, float]:
    if not isinstance(v, (list, tuple)) or len(v) != 3:
        raise InputError(f"scenario {src}: {key}: expected [x_cm, y_cm, heading_deg], got {yamlfile.brief(v)}")
    return tuple(_num(x, f"{key}[{i}]", src) for i, x in enumerate(v))  # type: ignore[return-value]


def from_dict(data: object, src: str) -> Scenario:
    if not isinstance(data, dict):
        raise InputError(f"scenario {src}: expected a mapping at the top level")
    known = {"name", "start", "servo_deg", "events"}
    for k in data:
        if k not in known:
            raise InputError(f"scenario {src}: {k}: unknown key (known: {', '.join(sorted(known))})")
    if "start" not in data:
        raise InputError(f"scenario {src}: start: missing")
    sc = Scenario(_text(data.get("name", Path(src).stem), "name", src), _triple(data["start"], "start", src),
                  _num(data.get("servo_deg", 0.0), "servo_deg", src))
    events = data.get("events") or []
    if not isinstance(events, list):
        raise InputError(f"scenario {src}: events: expected a list")
    for i, e in enumerate(events):
        key = f"events[{i}]"
        if not isinstance(e, dict) or "t_s" not in e:
            raise InputError(f"scenario {src}: {key}: expected a mapping with t_s")
        kinds = [k for k in e if k != "t_s"]
        if len(kinds) != 1 or kinds[0] not in ("rotate_deg", "drag_to", "freeze_camera_s", "fault"):
            raise InputError(f"scenario {src}: {key}: needs exactly one of rotate_deg, drag_to, freeze_camera_s, "
                             f"fault")
        ev = Event(_num(e["t_s"], f"{key}.t_s", src, lo=0.0))
        k = kinds[0]
        if k == "drag_to":
            ev.drag_to = _triple(e[k], f"{key}.drag_to", src)
        elif k == "fault":
            ev.fault = _text(e[k], f"{key}.fault", src)
        else:
            setattr(ev, k, _num(e[k], f"{key}.{k}", src, lo=0.0 if k == "freeze_camera_s" else -VALUE_LIMIT))
        sc.events.append(ev)
    sc.events.sort(key=lambda e: e.t_s)
    return sc


def load(name_or_path: str) -> Scenario:
    if name_or_path in BUILTINS:
        return builtin(name_or_path)
    if not name_or_path.strip():  # Path("") is the current folder
        raise InputError("scenario: empty name (sim1, sim2 or a scenario YAML file)")
    p = Path(name_or_path)
    if not p.exists():
        raise InputError(f"scenario {name_or_path!r}: not a built-in (sim1, sim2) and no such file")
    try:
        data = yamlfile.parse(yamlfile.read_text(p))
    except yamlfile.YamlProblem as exc:
        raise InputError(f"scenario {p}: {exc}") from None
    except (UnicodeDecodeError, OSError) as exc:
        raise InputError(f"scenario {p}: cannot read ({exc.__class__.__name__})") from None
    return from_dict(data, str(p))

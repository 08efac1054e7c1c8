"""``vdock sweep``: a grid (or list) of config overrides, each point one evaluation.

A point's identity is a hash of everything its results depend on: the full config after its
overrides, the evaluation settings, the number of runs, the seed and the vdock version.  Its
results are stored under that name in the sweep folder (``points/<id>.json``), so a point that
is already there is never run again.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Optional

from vdock import __version__, yamlfile
from vdock.calibration.config_edit import nested
from vdock.config import Config, overlay, to_dict
from vdock.errors import InputError

SWEEP_FILE = "sweep.json"
RESULT_FILES = ("results.csv", "results.json")
POINTS_DIR = "points"
_ID_LEN = 16


@dataclass
class Point:
    """One point of a sweep: its overrides (values as the schema took them), its config and identity."""

    overrides: dict[str, Any]
    cfg: Config
    id: str = ""


def _split_values(text: str) -> list[str]:
    """``a,b,[1,2]`` -> ``["a", "b", "[1,2]"]``: commas inside brackets or braces stay."""
    items, depth, cur = [], 0, ""
    for ch in text:
        if ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        if ch == "," and depth == 0:
            items.append(cur)
            cur = ""
        else:
            cur += ch
    items.append(cur)
    return items


def _is_key(key: str) -> bool:
    return all(part.isidentifier() for part in key.split("."))


def parse_set(text: str) -> tuple[str, list]:
    """One ``--set KEY=V1,V2,...``: the dotted key and its values, each read as a YAML 1.2 scalar
    (``0.003`` a number, ``true`` a boolean, ``[1, 2]`` a list)."""
    key, eq, values = text.partition("=")
    key = key.strip()
    if not eq or not key:
        raise InputError(f"--set {text}: expected KEY=VALUE[,VALUE...] (e.g. decision.pid_w.kp=0.003,0.005)")
    if not _is_key(key):
        raise InputError(f"--set {text}: {key!r} is not a dotted config key (e.g. decision.pid_w.kp)")
    out = []
    for item in _split_values(values):
        if not item.strip():
            raise InputError(f"--set {key}: an empty value in {values!r}")
        try:
            out.append(yamlfile.parse(item.strip()))
        except yamlfile.YamlProblem as exc:
            raise InputError(f"--set {key}: value {item.strip()!r} is not a YAML value ({exc})") from None
    return key, out


def _get(d: dict, key: str) -> Any:
    for part in key.split("."):
        d = d[part]
    return d


def _apply(base: Config, overrides: dict[str, Any]) -> Config:
    """``base`` with ``overrides`` (dotted keys), checked by the schema, the files they name read
    as ``--config``'s are (relative to the current folder); an error names the key."""
    return overlay(nested(overrides), copy.deepcopy(base), "--set", Path("."))


MAX_POINTS = 10_000  # above this a sweep needs --max-points (each point is a whole evaluation)


def build_points(base: Config, sets: list[str], zip_lists: bool = False, max_points: int = MAX_POINTS,
                 announce: Callable[[int], None] = lambda n: None) -> tuple[list[str], list[Point]]:
    """The keys and points of the sweep given by the ``--set`` texts: their grid (every
    combination), or with ``zip_lists`` the i-th value of every key together.  Everything is
    checked before any work: syntax, keys given twice or inside another key, a value the schema
    refuses, more than ``max_points`` points, two points with the same config.  ``announce`` gets
    the number of points before they are made (slow for a big grid)."""
    if not sets:
        raise InputError("--set: give at least one KEY=V1,V2,... to sweep over")
    parsed: dict[str, list] = {}
    for text in sets:
        key, values = parse_set(text)
        if key in parsed:
            raise InputError(f"--set {key}: given twice")
        inside = next((k for k in parsed if key.startswith(k + ".") or k.startswith(key + ".")), None)
        if inside is not None:
            raise InputError(f"--set {key} and --set {inside}: one is inside the other (a point would lose "
                             f"one of them); give the inner keys only")
        for v in values:  # each value alone first, so the error names this key and value
            _apply(base, {key: v})
        parsed[key] = values
    keys = list(parsed)
    if zip_lists:
        lengths = {len(v) for v in parsed.values()}
        if len(lengths) > 1:
            raise InputError("--zip: the --set lists differ in length ("
                             + ", ".join(f"{k} {len(v)}" for k, v in parsed.items()) + ")")
        count = len(next(iter(parsed.values())))
    else:
        count = math.prod(len(v) for v in parsed.values())
    if count > max_points:
        raise InputError(f"--set: {count} points (" + " x ".join(str(len(v)) for v in parsed.values())
                         + f" values) is more than --max-points {max_points}; raise it to run them all")
    announce(count)
    combos = zip(*parsed.values()) if zip_lists else itertools.product(*parsed.values())
    points, seen = [], {}
    for combo in combos:
        cfg = _apply(base, dict(zip(keys, combo)))
        d = to_dict(cfg)
        p = Point({k: _get(d, k) for k in keys}, cfg)
        same = seen.setdefault(json.dumps(d, sort_keys=True), p)
        if same is not p:
            raise InputError(f"--set: {_shown(same.overrides)} and {_shown(p.overrides)} give the same config; "
                             f"give each value once")
        points.append(p)
    return keys, points


IMAGE_ONLY_KEYS = ("detector", "benchmark.colours", "sim.real_light")  # read only from rendered images


def check_keys_matter(keys: list[str], camera: str) -> None:
    """Refuse sweeping a key that only the rendered camera's images depend on with the analytic
    camera: every point would be the same evaluation."""
    if camera == "rendered":
        return
    for key in keys:
        if any(key == k or key.startswith(k + ".") for k in IMAGE_ONLY_KEYS):
            raise InputError(f"--set {key}: has no effect with the analytic camera (it reads no image); "
                             f"add --camera rendered")


def point_id(cfg: Config, settings: Any, runs: int, seed: int) -> str:
    """The identity of a point's results: a hash of the full config, the settings, runs, seed, version."""
    text = json.dumps({"vdock": __version__, "config": to_dict(cfg), "settings": asdict(settings), "runs": runs,
                       "seed": seed}, sort_keys=True, allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()[:_ID_LEN]


def assign_ids(points: list[Point], settings: Any, runs: int, seed: int) -> str:
    """Give each point its identity; returns the sweep's own (a hash of its points', in order)."""
    for p in points:
        p.id = point_id(p.cfg, settings, runs, seed)
    return hashlib.sha256("\n".join(p.id for p in points).encode()).hexdigest()[:_ID_LEN]


def _shown(overrides: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in overrides.items())


def is_point_file(path: Path) -> bool:
    """Whether ``path`` is named like a point's stored results (``points/<16 hex>.json|.csv``, or the
    ``.csv.partial`` of an interrupted point)."""
    stem, _, suffix = path.name.partition(".")
    return suffix in ("json", "csv", "csv.partial") and len(stem) == _ID_LEN and all(c in "0123456789abcdef"
                                                                                       for c in stem)


def load_point(path: Path, pid: str) -> Optional[dict]:
    """The stored results of point ``pid``, or None when missing or not a whole point file."""
    try:
        d = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(d, dict) or d.get("id") != pid or not isinstance(d.get("report"), dict):
        return None
    return d


def read_sweep(folder: Path) -> Optional[dict]:
    """The ``sweep.json`` of an earlier sweep in ``folder``, or None."""
    try:
        d = json.loads((folder / SWEEP_FILE).read_text())
    except (OSError, ValueError):
        return None
    return d if isinstance(d, dict) and isinstance(d.get("sweep"), str) else None


def _num(x: Optional[float], missing: float) -> float:
    return missing if x is None or (isinstance(x, float) and math.isnan(x)) else float(x)


def rank_key(report: dict) -> tuple:
    """Best first: the success rate, then the interval's lower bound, then lower heading p95,
    lateral p95 and median time to dock."""
    inf = math.inf
    return (-_num(report.get("success_rate"), -inf), -_num(report["success_rate_ci95"][0], -inf),
            _num(report["heading_deg"]["p95"], inf), _num(report["lateral_cm"]["p95"], inf),
            _num(report["time_s"]["median"], inf))


def ranked(points: list[dict]) -> list[dict]:
    """Points (``{"id", "overrides", "report", ...}``) best first, each with its ``rank`` (1 = best)."""
    out = sorted(points, key=lambda p: rank_key(p["report"]))
    return [{"rank": k + 1, **p} for k, p in enumerate(out)]


def result_row(p: dict, keys: list[str]) -> dict:
    """One ranked point as a CSV row."""
    r = p["report"]
    lo, hi = r["success_rate_ci95"]
    return {"rank": p["rank"], "id": p["id"], **{k: _csv_value(p["overrides"][k]) for k in keys},
            "runs": r["runs"], "docked": r["docked"], "success_rate": r["success_rate"], "ci95_lo": lo,
            "ci95_hi": hi, "time_median_s": r["time_s"]["median"], "time_p95_s": r["time_s"]["p95"],
            "lateral_p95_cm": r["lateral_cm"]["p95"], "heading_p95_deg": r["heading_deg"]["p95"],
            "failures": "; ".join(f"{k}: {v}" for k, v in sorted(r["failures"].items()))}


def _csv_value(v: Any) -> Any:
    return json.dumps(v) if isinstance(v, (list, dict, bool)) or v is None else v

"""Plots matching the paper's figures: trajectory (Fig. 7/10), states (Fig. 8/11),
u_B and dl over time (Fig. 9/12).  Matplotlib with the Agg backend only."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from vdock.benchmark import Marker  # noqa: E402
from vdock.config import Config  # noqa: E402
from vdock.fileio import atomic_path  # noqa: E402
from vdock.runlog import EVAL_PLOTS, RUN_PLOTS  # noqa: E402

STATE_COLOURS = {"Blind": "#7f7f7f", "Aiming": "#1f77b4", "Adistance": "#2ca02c", "Atangent": "#ff7f0e",
                 "Around": "#9467bd", "Parking": "#d62728", "Docked": "#000000"}
STATE_ORDER = ["Blind", "Aiming", "Adistance", "Atangent", "Around", "Parking"]


def save(fig, path: str | Path, flag: str = "output") -> None:
    """Write ``fig`` as ``path`` atomically (an earlier plot stays whole until it is replaced), then close it."""
    try:
        with atomic_path(path, flag) as tmp:
            fig.savefig(tmp, dpi=110)
    finally:
        plt.close(fig)


def _col(rows: Sequence[dict], key: str) -> list:
    return [r.get(key) for r in rows]


def draw_marker(ax, cfg: Config, entrance_half_cm: float = 15.0) -> None:
    m = Marker.of(cfg.benchmark)
    for p in (m.left, m.right):
        a, b = p.spine, p.point(p.length_cm)
        ax.plot([a[0], b[0]], [a[1], b[1]], color="k", lw=3, solid_capstyle="round", zorder=5)
    for name, c in (("L", "tab:green"), ("B", "k"), ("R", "tab:blue")):
        x, y, _ = m.vertex(name)
        ax.plot(x, y, "o", color=c, ms=5, zorder=6)
        ax.annotate(name, (x, y), textcoords="offset points", xytext=(4, 4), fontsize=8)
    bx = cfg.benchmark.vertex_b_cm[0]
    ax.plot([bx - entrance_half_cm, bx + entrance_half_cm], [0, 0], color="tab:red", lw=1.5, ls="--",
            label="entrance")


def draw_areas(ax, extent_cm: float) -> None:
    """Shade S1 (L hidden), S2 (R hidden) and S3 (all seen) in the approach zone."""
    e = extent_cm
    ax.fill([0, e, e], [0, -e, 0], color="tab:blue", alpha=0.06, lw=0)
    ax.fill([0, -e, -e], [0, -e, 0], color="tab:green", alpha=0.06, lw=0)
    ax.fill([0, e, -e], [0, -e, -e], color="tab:orange", alpha=0.06, lw=0)
    for s, (x, y) in {"S1": (0.7 * e, -0.25 * e), "S2": (-0.7 * e, -0.25 * e), "S3": (0.0, -0.8 * e)}.items():
        ax.text(x, y, s, fontsize=12, color="0.4", ha="center", va="center")


def _plot_by_state(ax, xs: list, ys: list, st: list, lw: float) -> None:
    """The path in one colour per state, segments joined end to end."""
    start = 0
    for i in range(1, len(xs) + 1):
        if i == len(xs) or st[i] != st[start]:
            seg = slice(start, min(i + 1, len(xs)))
            ax.plot(xs[seg], ys[seg], color=STATE_COLOURS.get(st[start], "k"), lw=lw)
            start = i


def trajectory_plot(rows: Sequence[dict], cfg: Config, path: str | Path, title: str = "") -> None:
    xs, ys, st = _col(rows, "x_cm"), _col(rows, "y_cm"), _col(rows, "state")
    fig, ax = plt.subplots(figsize=(7, 6))
    extent = max(60.0, max(max(abs(x) for x in xs), max(abs(y) for y in ys)) * 1.1)
    draw_areas(ax, extent)
    draw_marker(ax, cfg)
    _plot_by_state(ax, xs, ys, st, 1.8)
    for s in STATE_ORDER:
        if s in st:
            ax.plot([], [], color=STATE_COLOURS[s], lw=2, label=s)
    ax.plot(xs[0], ys[0], "s", color="k", ms=7)
    ax.annotate("Sc", (xs[0], ys[0]), textcoords="offset points", xytext=(6, -10))
    ax.plot(xs[-1], ys[-1], "*", color="tab:red", ms=12)
    ax.annotate("Ec", (xs[-1], ys[-1]), textcoords="offset points", xytext=(6, 4))
    for r in rows:
        if r.get("event"):
            ax.plot(r["x_cm"], r["y_cm"], "x", color="tab:red", ms=9, mew=2)
            ax.annotate(r["event"], (r["x_cm"], r["y_cm"]), textcoords="offset points", xytext=(6, 6),
                        fontsize=7, color="tab:red")
    # heading arrows every ~2 s
    step = max(1, len(rows) // 20)
    for r in rows[::step]:
        h = math.radians(r["heading_deg"])
        ax.arrow(r["x_cm"], r["y_cm"], 6 * math.cos(h), 6 * math.sin(h), head_width=2.5, color="0.3", lw=0.5,
                 length_includes_head=True)
    ax.set_xlim(-extent, extent)
    ax.set_ylim(-extent, 0.35 * extent)
    ax.set_aspect("equal")
    if extent > 120:  # the last metre is what matters: zoom on it
        ins = ax.inset_axes([0.60, 0.66, 0.38, 0.32])
        draw_marker(ins, cfg)
        _plot_by_state(ins, xs, ys, st, 1.5)
        ins.set_xlim(-60, 60)
        ins.set_ylim(-60, 15)
        ins.set_aspect("equal")
        ins.tick_params(labelsize=6)
        ins.grid(alpha=0.3)
    ax.set_xlabel("x_g (cm)")
    ax.set_ylabel("y_g (cm)")
    ax.set_title(title or "Docking trajectory (top view)")
    ax.legend(loc="upper left", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save(fig, path)


def states_plot(rows: Sequence[dict], path: str | Path, title: str = "") -> None:
    t = _col(rows, "t_s")
    idx = {s: i for i, s in enumerate(STATE_ORDER)}
    y = [idx.get(s, len(STATE_ORDER)) for s in _col(rows, "state")]
    fig, ax = plt.subplots(figsize=(7, 3))
    ax.step(t, y, where="post", color="tab:blue")
    ax.set_yticks(range(len(STATE_ORDER)))
    ax.set_yticklabels([f"{i} {s}" for i, s in enumerate(STATE_ORDER)])
    ax.set_xlabel("t (s)")
    ax.set_title(title or "State over time")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save(fig, path)


def features_plot(rows: Sequence[dict], path: str | Path, u0: float, l_set: float, title: str = "") -> None:
    t = _col(rows, "t_s")
    nan = float("nan")
    ub = [nan if v is None else v for v in _col(rows, "u_B")]
    dl = [nan if v is None else v for v in _col(rows, "dl")]
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 4.5), sharex=True)
    a1.plot(t, ub, color="tab:blue")
    a1.axhline(u0, color="0.5", ls="--", lw=0.8)
    a1.set_ylabel("u_B (px)")
    a2.plot(t, dl, color="tab:green")
    a2.axhline(l_set, color="0.5", ls="--", lw=0.8)
    a2.set_ylabel("dl (px)")
    a2.set_xlabel("t (s)")
    for a in (a1, a2):
        a.grid(alpha=0.3)
    a1.set_title(title or "Image features")
    fig.tight_layout()
    save(fig, path)


def run_plots(rows: Sequence[dict], cfg: Config, out: Path, name: str) -> list[Path]:
    paths = [out / name for name in RUN_PLOTS]
    trajectory_plot(rows, cfg, paths[0], f"{name}: trajectory")
    states_plot(rows, paths[1], f"{name}: states")
    features_plot(rows, paths[2], cfg.camera.u0_px, cfg.decision.l_set_px, f"{name}: u_B and dl")
    return paths


_FAIL_COLOURS = {"dock_not_found": "#7f7f7f", "lost_during_approach": "#ff7f0e", "timeout": "#d62728",
                 "gate_failed": "#9467bd", "no_contact": "#8c564b", "driver_fault": "#e377c2"}
_ERROR_COLOUR, _OTHER_COLOUR = "black", "#17becf"


def outcome_groups(results) -> list[tuple[str, str, list]]:
    """The runs by outcome for the map, every run in one group: (legend label with the count,
    colour, runs).  Docked, each failure reason, then the runs that raised an error (``error: ...``,
    on a worker or the cluster) and any other reason; a group's label says how many of its runs
    have no start to show (a run whose plan itself failed)."""
    def label(name: str, runs: list) -> str:
        hidden = sum(1 for r in runs if not all(math.isfinite(c) for c in r.start[:2]))
        return f"{name} ({len(runs)}" + (f", {hidden} with no start" if hidden else "") + ")"

    failed = [r for r in results if not r.docked]
    errors = [r for r in failed if (r.reason or "").startswith("error:")]
    other = [r for r in failed if r.reason not in _FAIL_COLOURS and not (r.reason or "").startswith("error:")]
    groups = [("docked", "tab:green", [r for r in results if r.docked])]
    groups += [(reason, col, [r for r in failed if r.reason == reason]) for reason, col in _FAIL_COLOURS.items()]
    groups += [("error", _ERROR_COLOUR, errors), ("other", _OTHER_COLOUR, other)]
    return [(label(name, runs), col, runs) for name, col, runs in groups if runs]


def eval_plots(results, cfg: Config, out: Path) -> list[Path]:
    """A map of the start positions coloured by outcome (every run, those that raised included),
    and the error distributions."""
    import numpy as np

    p1, p2 = (out / name for name in EVAL_PLOTS)
    fig, ax = plt.subplots(figsize=(7, 6))
    shown = [abs(c) for r in results for c in r.start[:2] if math.isfinite(c)]
    ext = max(100.0, max(shown, default=0.0) * 1.05)
    draw_areas(ax, ext)
    draw_marker(ax, cfg)
    for label, col, runs in outcome_groups(results):
        docked = runs[0].docked
        ax.scatter([r.start[0] for r in runs], [r.start[1] for r in runs], s=6 if docked else 28, c=col,
                   marker="o" if docked else "x", label=label)
    ax.set_xlim(-ext, ext)
    ax.set_ylim(-ext, 0.2 * ext)
    ax.set_aspect("equal")
    ax.set_xlabel("x_g (cm)")
    ax.set_ylabel("y_g (cm)")
    raised = sum(1 for r in results if (r.reason or "").startswith("error:"))
    ax.set_title(f"Start positions by outcome ({len(results)} runs" + (f", {raised} raised an error" if raised else "")
                 + ")")
    ax.legend(loc="upper left", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save(fig, p1)
    ok = [r for r in results if r.docked]
    fig, axs = plt.subplots(1, 3, figsize=(11, 3.2))
    data = [(np.abs([r.x_cm for r in ok]), "|lateral offset| (cm)"),
            (np.abs([r.heading_err_deg for r in ok]), "|heading error| (deg)"),
            (np.array([r.t_s for r in ok]), "time to dock (s)")]
    for a, (d, label) in zip(axs, data):
        if len(d):
            a.hist(d, bins=30, color="tab:blue", alpha=0.8)
            a.axvline(np.percentile(d, 95), color="tab:red", ls="--", lw=1, label="p95")
            a.legend(fontsize=8)
        a.set_xlabel(label)
        a.grid(alpha=0.3)
    axs[0].set_ylabel("runs")
    fig.tight_layout()
    save(fig, p2)
    return [p1, p2]


def sweep_plots(points: Sequence[dict], keys: Sequence[str], out: Path) -> list[Path]:
    """Per swept key, ``sweep_<key>.png``: the success rate with its 95 % interval against the
    key's value, one line per combination of the other keys' values."""
    paths = []
    for key in keys:
        others = [k for k in keys if k != key]
        values = list(dict.fromkeys(_plot_value(p["overrides"][key]) for p in points))
        numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
        pos = {v: (v if numeric else i) for i, v in enumerate(values)}
        groups: dict[tuple, list[dict]] = {}
        for p in points:
            groups.setdefault(tuple(_plot_value(p["overrides"][k]) for k in others), []).append(p)
        span = (max(pos.values()) - min(pos.values())) or 1.0
        fig, ax = plt.subplots(figsize=(6.4, 4.2))
        for n, (rest, members) in enumerate(groups.items()):
            members = sorted(members, key=lambda p: pos[_plot_value(p["overrides"][key])])
            dodge = (n - (len(groups) - 1) / 2) * 0.012 * span  # lines of equal results stay apart
            xs = [pos[_plot_value(p["overrides"][key])] + dodge for p in members]
            rate = [100 * (p["report"]["success_rate"] or 0.0) for p in members]
            lo = [r - 100 * p["report"]["success_rate_ci95"][0] for r, p in zip(rate, members)]
            hi = [100 * p["report"]["success_rate_ci95"][1] - r for r, p in zip(rate, members)]
            label = ", ".join(f"{k.rsplit('.', 1)[-1]}={v}" for k, v in zip(others, rest)) or None
            ax.errorbar(xs, rate, yerr=[lo, hi], marker="o", capsize=4, lw=1.2, label=label,
                        color=f"C{n % 10}")
        ax.set_xticks(list(pos.values()), [str(v) for v in values])
        ax.set_xlabel(key)
        ax.set_ylabel("docked (%), 95 % interval")
        ax.set_ylim(min(ax.get_ylim()[0], 90.0), 101.0)
        ax.set_title(f"Sweep over {key}")
        ax.grid(alpha=0.3)
        if others:
            ax.legend(fontsize=8)
        fig.tight_layout()
        path = out / f"sweep_{key}.png"
        save(fig, path, "--out")
        paths.append(path)
    return paths


def _plot_value(v):
    """A hashable, printable form of an override's value (lists as tuples, mappings as JSON)."""
    if isinstance(v, dict):
        import json

        return json.dumps(v, sort_keys=True)
    return tuple(v) if isinstance(v, list) else v

"""``vdock sweep``: one ``vdock eval`` per point of a grid of config overrides, ranked.

The sweep folder (``--out``) holds ``sweep.json`` (what the sweep is), ``points/<id>.json`` and
``.csv`` (each point's report and runs, written when the point is done), ``results.csv`` and
``results.json`` (ranked) and ``sweep_<key>.png``.  Rerun with the same ``--out``, the same sweep
resumes: points already there are reused.  A folder holding anything else (another sweep, other
files) is refused unless ``--force``, which replaces vdock's sweep files but keeps the points the
new sweep shares (a point's name is a hash of its config, settings, runs and seed) and never
touches other files; the earlier sweep's files are removed only when the new sweep is done, so
an interrupted one loses nothing.
"""

from __future__ import annotations

import sys
import time
from dataclasses import asdict
from pathlib import Path

from vdock import config
from vdock.argtypes import integer, path
from vdock.commands.eval_cmd import (add_eval_arguments, count_of, eval_settings, open_runner, progress_bar,
                                     report_errors, say, streamed_runs, terminate_as_interrupt, write_runs)
from vdock.errors import InputError, noted
from vdock.fileio import PARTIAL, add_force, check_run_dir, partial_name
from vdock.runlog import write_json, write_rows
from vdock.sweep import (MAX_POINTS, POINTS_DIR, RESULT_FILES, SWEEP_FILE, assign_ids, build_points,
                         check_keys_matter, is_point_file, load_point, ranked, read_sweep, result_row)


ANNOUNCE_POINTS = 1000  # from this many points, their count is said before they are checked


def add_parser(sub, add_config, triple) -> None:
    p = sub.add_parser("sweep", help="vdock eval over a grid of config overrides, ranked (resumable)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=V1,V2,...",
                   help="a config key and its values (repeat for a grid: every combination is a point)")
    p.add_argument("--zip", action="store_true",
                   help="a list instead of a grid: point i takes the i-th value of every --set")
    add_eval_arguments(p, default_runs=100)
    p.add_argument("--max-points", type=integer(1, 10**9), default=MAX_POINTS, metavar="N",
                   help=f"refuse a grid of more points than this (default {MAX_POINTS})")
    p.add_argument("--out", type=path, default="runs/sweep", metavar="DIR", help="sweep folder (default runs/sweep)")
    add_force(p)
    add_config(p)


def _check_out(out: Path, sweep_id: str, args, plots: list[str]) -> dict | None:
    """Refuse or accept ``--out`` before any work; returns the earlier sweep found there, if any."""
    prev = read_sweep(out) if out.is_dir() else None
    record_file = out / SWEEP_FILE
    if prev is None and (record_file.exists() or record_file.is_symlink()):  # there, but not a sweep's record
        if not args.force:
            raise InputError(f"--out {out}: {record_file} is unreadable or corrupt (not a sweep's record); add "
                             f"--force to replace the sweep in it, or choose another folder")
        check_run_dir(out, "--out", True, (SWEEP_FILE, *RESULT_FILES), (args.config,))
        return None  # (with --force: a damaged sweep of vdock's, replaced)
    same = prev is not None and prev["sweep"] == sweep_id
    if prev is not None and not same and not args.force:
        raise InputError(f"--out {out}: holds another sweep ({len(prev.get('points', []))} points over "
                         f"{', '.join(prev.get('keys', []))}); add --force to replace it (points the two share "
                         f"are kept), or choose another folder")
    if prev is None and out.is_dir():  # not a sweep's folder: a file named like our outputs is the user's
        theirs = [n for n in (*RESULT_FILES, *plots, POINTS_DIR) if (out / n).exists() or (out / n).is_symlink()]
        if theirs:
            raise InputError(f"--out {out}: {theirs[0]} in it is not from a sweep (no {SWEEP_FILE}) and would be "
                             f"overwritten, even with --force; choose another folder")
    check_run_dir(out, "--out", args.force or same, (SWEEP_FILE, *RESULT_FILES), (args.config,))
    return prev


def _is_plot_name(name: object) -> bool:
    return isinstance(name, str) and name.startswith("sweep_") and name.endswith(".png") and "/" not in name


def _prepare(out: Path, prev: dict | None, record: dict) -> None:
    """Create the folder and write ``sweep.json`` first (an interrupted sweep is then resumed as
    the same sweep).  Nothing of an earlier sweep is removed here: its plots that this sweep does
    not make are listed in ``record["replaces"]`` and removed, with its points this one does not
    share, only when this sweep is done (:func:`_clear_replaced`)."""
    replaces = list(prev.get("replaces", [])) if prev is not None else []
    if prev is not None and prev["sweep"] != record["sweep"]:
        replaces += prev.get("plots", [])
    replaced = sorted({n for n in replaces if _is_plot_name(n)} - set(record["plots"]))
    if replaced:
        record["replaces"] = replaced
    try:
        (out / POINTS_DIR).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--out {out}: {exc.strerror}") from None
    write_json(out / SWEEP_FILE, record)


def _clear_replaced(out: Path, record: dict) -> None:
    """When the sweep is done: remove an earlier sweep's plots that this one replaced and the
    points (and interrupted points' ``.partial`` runs) that are not this sweep's."""
    keep = {p["id"] for p in record["points"]}
    old = [out / n for n in record.get("replaces", [])]
    old += [q for q in (out / POINTS_DIR).iterdir() if is_point_file(q)
            and (q.name.partition(".")[0] not in keep or q.name.endswith(PARTIAL))]
    try:
        for q in old:
            if q.is_file() or q.is_symlink():
                q.unlink()
    except OSError as exc:
        raise InputError(f"--out {out}: cannot remove the earlier sweep's {q.name} ({exc.strerror})") from None
    if record.get("replaces"):
        write_json(out / SWEEP_FILE, {k: v for k, v in record.items() if k != "replaces"})


def run(args) -> int:
    from tqdm import tqdm

    from vdock.plots import sweep_plots
    from vdock.sim.evaluation import report

    base = config.load(args.config)
    s = eval_settings(args, base)
    def announce(n: int) -> None:  # a big grid takes a while to check, point by point: say what comes
        if n >= ANNOUNCE_POINTS:
            say(f"sweep: {count_of(n, 'point')} x {count_of(args.runs, 'run')} = {count_of(n * args.runs, 'run')}; "
                f"checking every point's config")

    keys, points = build_points(base, args.sets, args.zip, args.max_points, announce)
    check_keys_matter(keys, s.camera)
    sweep_id = assign_ids(points, s, args.runs, args.seed)
    out = Path(args.out)
    plot_names = [f"sweep_{k}.png" for k in keys]
    prev = _check_out(out, sweep_id, args, plot_names)
    record = {"sweep": sweep_id, "keys": keys, "set": args.sets, "zip": args.zip, "runs": args.runs,
              "seed": args.seed, "settings": asdict(s), "config_file": args.config,
              "points": [{"id": p.id, "overrides": p.overrides} for p in points],
              "plots": plot_names}
    done, reused = [], 0
    t0 = time.perf_counter()

    def points_done() -> str:  # a Ctrl-C between a point's last run and its JSON is said too
        return f"{len(done)} of {count_of(len(points), 'point')} done in {out} (the same command resumes)"

    with terminate_as_interrupt(), open_runner(args, say) as (run_many, where):
        _prepare(out, prev, record)
        with noted(points_done):  # (a vdock error there too: the points done are kept)
            bar = tqdm(total=len(points), desc="points", unit="point", file=sys.stderr, disable=None)
            for k, p in enumerate(points):
                stored = out / POINTS_DIR / f"{p.id}.json"
                d = load_point(stored, p.id) if stored.with_suffix(".csv").is_file() else None
                if d is None:  # not there, or half of it: computed (again)
                    t1 = time.perf_counter()
                    partial = out / POINTS_DIR / partial_name(f"{p.id}.csv")
                    with streamed_runs(partial) as keep:  # an interrupted point keeps its finished runs there
                        results = run_many(p.cfg, s, args.runs, args.seed, progress_bar(args.runs, f"point {k + 1}"),
                                           keep)
                    report_errors(results)
                    d = {"id": p.id, "overrides": p.overrides, "runs": args.runs, "seed": args.seed,
                         "report": report(results), "wall_s": round(time.perf_counter() - t1, 2), "executor": where}
                    write_runs(stored.with_suffix(".csv"), results)
                    write_json(stored, d)  # last: a point is done when its JSON is there
                    partial.unlink(missing_ok=True)
                else:
                    reused += 1
                done.append({"id": p.id, "overrides": p.overrides, "report": d["report"], "wall_s": d.get("wall_s")})
                bar.update()
            bar.close()
    wall = time.perf_counter() - t0
    best = ranked(done)
    write_json(out / "results.json", {"sweep": sweep_id, "keys": keys, "runs": args.runs, "seed": args.seed,
                                      "settings": asdict(s), "points": best})
    rows = [result_row(p, keys) for p in best]
    write_rows(out / "results.csv", rows, list(rows[0]))
    plots = sweep_plots(best, keys, out)
    _clear_replaced(out, record)
    _print_summary(best, keys, reused, wall, where, out, plots)
    return 0


def _print_summary(best: list[dict], keys: list[str], reused: int, wall: float, where: str, out: Path,
                   plots: list[Path]) -> None:
    n = len(best)
    print(f"{count_of(n, 'point')} x {count_of(best[0]['report']['runs'], 'run')}: {n - reused} computed, {reused} reused "
          f"(already in {out}), {wall:.1f} s wall, {where}")
    for p in best:
        r = p["report"]
        lo, hi = r["success_rate_ci95"]
        over = " ".join(f"{k}={p['overrides'][k]}" for k in keys)
        hd, lat, ts = r["heading_deg"]["p95"], r["lateral_cm"]["p95"], r["time_s"]["median"]
        extra = f", heading p95 {hd:.2f} deg, lateral p95 {lat:.3f} cm, time median {ts:.1f} s" if hd is not None else ""
        fails = (", failures: " + ", ".join(f"{k} {v}" for k, v in sorted(r["failures"].items()))
                 if r["failures"] else "")
        print(f"  {p['rank']:3d}. {over}: {r['docked']}/{r['runs']} docked "
              f"({100 * lo:.1f}-{100 * hi:.1f} %){extra}{fails}")
    print("wrote " + ", ".join(str(q) for q in [out / "results.csv", out / "results.json", *plots]))

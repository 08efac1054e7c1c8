"""``vdock eval``: Monte-Carlo dockings from random starts, with disturbances."""

from __future__ import annotations

import sys
import time
from contextlib import contextmanager
from dataclasses import asdict
from pathlib import Path
from typing import Callable, Iterator

from vdock import config
from vdock.argtypes import address, integer, number, path
from vdock.errors import InputError, noted
from vdock.fileio import RunFolder, add_force, check_run_dir, partial_name
from vdock.runlog import EVAL_FILES, CsvLog, json_text, write_json, write_rows


def add_parser(sub, add_config, triple) -> None:
    p = sub.add_parser("eval", help="success rate and errors over many random dockings")
    add_eval_arguments(p, default_runs=200)
    p.add_argument("--out", type=path, default="runs/eval", metavar="DIR")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    add_force(p)
    add_config(p)


def add_eval_arguments(p, default_runs: int) -> None:
    """The flags of one evaluation (``vdock eval``, and each point of ``vdock sweep``)."""
    p.add_argument("--runs", type=integer(1, 1_000_000), default=default_runs,
                   help=f"number of dockings (default {default_runs})")
    p.add_argument("--jobs", type=integer(1, 256), default=None, help="worker processes (default 1)")
    p.add_argument("--cluster", type=address, metavar="ADDRESS",
                   help="run on the Dask scheduler at ADDRESS (tcp://host:8786) instead of local processes")
    p.add_argument("--retries", type=integer(0, 100), default=None,
                   help="with --cluster: times a run that raises is tried again (default 2)")
    p.add_argument("--camera", choices=["analytic", "rendered"], default="analytic")
    from vdock.cli import add_light
    add_light(p)
    p.add_argument("--seed", type=integer(0, 2**32 - 1), default=0)
    p.add_argument("--noise-px", type=number(0, 100), default=None,
                   help="feature noise (default 1.0 px with the analytic camera, 0 with the rendered one)")
    p.add_argument("--drop", type=number(0, 1), default=None,
                   help="dropped-frame probability (default 0.05 analytic, 0 rendered)")
    p.add_argument("--latency", type=integer(0, 100), default=None, help="camera latency in cycles (default 0)")
    p.add_argument("--backlash-deg", type=number(0, 90), default=None, help="servo backlash (default 0)")
    p.add_argument("--servo-lag-s", type=number(0, 10), default=None, help="servo first-order lag (default 0)")
    p.add_argument("--slip", type=number(0, 1), default=None, help="wheel slip fraction, up to (default 0)")
    p.add_argument("--kicks", type=number(0, 1), default=None, help="share of runs with a heading kick (default 0)")
    p.add_argument("--kick-max-deg", type=number(0, 180), default=None, help="largest kick (default 90)")
    p.add_argument("--drags", type=number(0, 1), default=None, help="share of runs with a drag (default 0)")
    p.add_argument("--drag-max-cm", type=number(0, 1000), default=None, help="longest drag (default 100)")


_MAP = {"noise_px": "feature_noise_px", "drop": "drop_prob", "latency": "latency_cycles",
        "backlash_deg": "servo_backlash_deg", "servo_lag_s": "servo_lag_s", "slip": "slip", "kicks": "kick_prob",
        "kick_max_deg": "kick_max_deg", "drags": "drag_prob", "drag_max_cm": "drag_max_cm"}


def eval_settings(args, cfg: config.Config):
    """The evaluation's settings from the flags; ``--light`` goes into ``cfg``."""
    from vdock.sim.evaluation import EvalSettings

    if args.light is not None:
        if args.camera != "rendered":
            raise InputError("--light needs --camera rendered")
        cfg.sim.real_light = args.light
    if args.cluster is not None and args.jobs is not None:
        raise InputError("--jobs and --cluster: give one (a cluster has its own workers)")
    if args.cluster is None and args.retries is not None:
        raise InputError("--retries needs --cluster (a local run that raises is not tried again)")
    s = EvalSettings(camera=args.camera)
    if args.camera == "rendered":
        # the rendered camera has its own noise and misses, and its own tracker: no feature-level extras
        s.feature_noise_px, s.drop_prob = 0.0, 0.0
    for a, k in _MAP.items():  # argparse has checked the ranges
        v = getattr(args, a)
        if v is not None:
            setattr(s, k, v)
    return s


Runner = Callable[..., list]  # (cfg, settings, runs, seed, progress, on_run) -> results in index order


@contextmanager
def open_runner(args, notify: Callable[[str], None]) -> Iterator[tuple[Runner, str]]:
    """The runs' executor for the flags: local processes (``--jobs``) or a Dask cluster (``--cluster``),
    and its description for the summary line."""
    from vdock.sim.evaluation import run_many

    if args.cluster is None:
        jobs = args.jobs or 1
        yield (lambda cfg, s, runs, seed, progress, on_run: run_many(cfg, s, runs, seed, jobs, progress, on_run),
               f"{jobs} job(s)")
        return
    from vdock.sim.cluster import Cluster

    with Cluster(args.cluster, retries=2 if args.retries is None else args.retries, notify=notify) as c:
        yield c.run_many, f"cluster {args.cluster} ({c.workers()} workers)"


def progress_bar(total: int, desc: str, unit: str = "run", leave: bool = False):
    """A tqdm bar on stderr (hidden when stderr is not a terminal) as an iterable wrapper."""
    from tqdm import tqdm

    return lambda it: tqdm(it, total=total, desc=desc, unit=unit, file=sys.stderr, disable=None, leave=leave)


def say(msg: str) -> None:
    """A line on stderr that does not break a progress bar."""
    from tqdm import tqdm

    tqdm.write(msg, file=sys.stderr)


def report_errors(results: list) -> None:
    """Say on stderr which runs raised (they are counted as failed runs)."""
    from vdock.sim.evaluation import errors_of

    bad = errors_of(results)
    if bad:
        say(f"{len(bad)} run(s) raised an error and count as failed: "
            + "; ".join(f"run {r.index}: {r.reason}" for r in bad[:5]) + ("; ..." if len(bad) > 5 else ""))


RUN_FIELDS = ("index", "x0_cm", "y0_cm", "heading0_deg", "docked", "reason", "t_s", "x_cm", "heading_err_deg",
              "retries")


def run_row(r) -> dict:
    """One run (start, outcome, final errors) as a CSV row."""
    return dict(zip(RUN_FIELDS, (r.index, r.start[0], r.start[1], r.start[2], int(r.docked), r.reason or "", r.t_s,
                                 r.x_cm, r.heading_err_deg, r.retries)))


def write_runs(path, results: list) -> None:
    """The runs, one row each in index order, as CSV (atomically)."""
    write_rows(path, [run_row(r) for r in sorted(results, key=lambda r: r.index)], RUN_FIELDS)


def count_of(n: int, thing: str) -> str:
    """``1 run``, ``2 runs``."""
    return f"{n} {thing}" + ("" if n == 1 else "s")


@contextmanager
def terminate_as_interrupt() -> Iterator[None]:
    """SIGTERM (``kill``) ends the work like Ctrl-C: workers stopped, finished runs kept and said."""
    import signal

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


@contextmanager
def streamed_runs(partial: Path, flag: str = "--out") -> Iterator[Callable]:
    """A writer that appends each finished run to ``partial`` (flushed per run), so an evaluation
    that ends early keeps them: Ctrl-C, a lost cluster or another vdock error then says in its one
    line how many runs are kept there.  The caller writes the whole result set when it is done;
    a ``partial`` with no run in it is removed."""
    try:
        log = CsvLog(partial, RUN_FIELDS)
    except OSError as exc:
        raise InputError(f"{flag} {partial}: cannot write ({exc.strerror})") from None
    count = 0

    def keep(r) -> None:
        nonlocal count
        try:
            log.write(run_row(r))
        except OSError as exc:  # not the cluster's fault: said as what it is
            raise InputError(f"{flag} {partial}: cannot write ({exc.strerror})") from None
        count += 1

    def kept() -> str:
        return f"{count_of(count, 'finished run')} kept in {partial}" if count else "no run had finished"

    try:
        with noted(kept):
            yield keep
    finally:
        log.close()
        if not count:
            partial.unlink(missing_ok=True)


def run(args) -> int:
    from vdock.sim.evaluation import report

    cfg = config.load(args.config)
    s = eval_settings(args, cfg)
    check_run_dir(args.out, "--out", args.force, EVAL_FILES, (args.config,))
    with terminate_as_interrupt(), open_runner(args, say) as (run_many, where), \
            RunFolder(args.out, "--out", EVAL_FILES) as out:
        # the earlier run in --out stays until this one is done
        t0 = time.perf_counter()
        with streamed_runs(out.partial("runs.csv")) as keep:
            results = run_many(cfg, s, args.runs, args.seed, progress_bar(args.runs, "dockings"), keep)
        wall = time.perf_counter() - t0
        report_errors(results)
        rep = report(results)
        from vdock.plots import eval_plots

        kept = f"the finished runs are in {out / partial_name('runs.csv')}"
        earlier = f"the earlier run in {out} is unchanged; " if out.earlier else ""
        with noted(lambda: f"{earlier}{kept}"):
            plots = eval_plots(results, cfg, out.new)
            write_runs(out.new / "runs.csv", results)
            write_json(out.new / "report.json", {**rep, "seed": args.seed, "settings": asdict(s),
                                                 "wall_s": round(wall, 2), "executor": where})
        with noted(lambda: kept):  # the report and the runs first: one that cannot be replaced stops the rest
            written = out.commit(["report.json", "runs.csv", *(p.name for p in plots)])
    if args.json:
        print(json_text(rep))
    else:
        lo, hi = rep["success_rate_ci95"]
        print(f"{rep['docked']}/{rep['runs']} docked: {100 * rep['success_rate']:.2f} % "
              f"(95 % interval {100 * lo:.2f}-{100 * hi:.2f} %), {wall:.1f} s wall, {where}")
        for k, unit in (("time_s", "s"), ("lateral_cm", "cm"), ("heading_deg", "deg")):
            v = rep[k]
            print(f"  {k:12s} " + "  ".join(f"{n} {x:.3f} {unit}" for n, x in v.items() if x is not None))
        if rep["failures"]:
            print("  failures: " + ", ".join(f"{k} {v}" for k, v in sorted(rep["failures"].items())))
        print("wrote " + ", ".join(map(str, written)))
    return 0

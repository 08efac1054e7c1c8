"""Monte-Carlo evaluation: many dockings from random starts with disturbances.

Run i draws everything from ``numpy.random.default_rng([seed, i])``, so the
results for a seed are the same whatever the number of worker processes.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Callable, Iterable, Optional

import numpy as np

from vdock.config import Config, from_dict, to_dict
from vdock.errors import is_ctrl_c
from vdock.geometry import wrap_deg
from vdock.sim.disturbance import Disturbance
from vdock.sim.scenario import Event, Scenario


@dataclass
class EvalSettings:
    """The approach zone and the disturbances of an evaluation."""

    camera: str = "analytic"
    dist_min_cm: float = 60.0
    dist_max_cm: float = 400.0
    bearing_max_deg: float = 80.0  # from the entrance normal
    feature_noise_px: float = 1.0
    drop_prob: float = 0.05
    latency_cycles: int = 0
    servo_backlash_deg: float = 0.0
    servo_lag_s: float = 0.0
    slip: float = 0.0
    kick_prob: float = 0.0  # chance that a run gets a heading kick at a random time
    kick_max_deg: float = 90.0
    drag_prob: float = 0.0  # chance that a run gets dragged at a random time
    drag_max_cm: float = 100.0
    events_t_max_s: float = 40.0


@dataclass
class RunResult:
    index: int
    start: tuple[float, float, float]
    docked: bool
    reason: Optional[str]
    t_s: float
    x_cm: float
    heading_err_deg: float
    retries: int
    events: list = field(default_factory=list)


def _in_zone(x: float, y: float, s: EvalSettings) -> tuple[float, float]:
    """Clamp a point into the approach zone (in front of the V, within the bearing range)."""
    d = min(max(math.hypot(x, y), 45.0), s.dist_max_cm)
    phi = math.degrees(math.atan2(x, -y))
    phi = max(-s.bearing_max_deg, min(s.bearing_max_deg, phi))
    return d * math.sin(math.radians(phi)), -d * math.cos(math.radians(phi))


def plan_run(i: int, seed: int, s: EvalSettings) -> tuple[Scenario, Disturbance]:
    rng = np.random.default_rng([seed, i])
    d = rng.uniform(s.dist_min_cm, s.dist_max_cm)
    phi = math.radians(rng.uniform(-s.bearing_max_deg, s.bearing_max_deg))
    x, y = d * math.sin(phi), -d * math.cos(phi)
    h = rng.uniform(-180.0, 180.0)
    events = []
    if rng.random() < s.kick_prob:
        events.append(Event(float(rng.uniform(2.0, s.events_t_max_s)),
                            rotate_deg=float(rng.uniform(-s.kick_max_deg, s.kick_max_deg))))
    if rng.random() < s.drag_prob:
        t = float(rng.uniform(2.0, s.events_t_max_s))
        ang = rng.uniform(0, 2 * math.pi)
        r = rng.uniform(0.2, 1.0) * s.drag_max_cm
        events.append(Event(t, drag_by=(r * math.cos(ang), r * math.sin(ang))))
    dist = Disturbance(s.feature_noise_px, s.drop_prob, s.latency_cycles, s.servo_backlash_deg, s.servo_lag_s,
                       s.slip, int(rng.integers(1 << 31)))
    return Scenario(f"run{i}", (x, y, h), 0.0, sorted(events, key=lambda e: e.t_s)), dist


def run_one(args: tuple[int, int, dict, dict]) -> RunResult:
    """One evaluation run (a top-level function so worker processes can call it)."""
    from vdock.sim.runner import simulate

    i, seed, cfg_d, set_d = args
    cfg = from_dict(cfg_d)
    s = EvalSettings(**set_d)
    sc, dist = plan_run(i, seed, s)
    # a tracker tuned to the camera: its measurement noise is the feature noise
    cfg.tracker.meas_sigma_px = max(cfg.tracker.meas_sigma_px, s.feature_noise_px)
    source = None
    if s.camera == "rendered":
        from vdock.sim.rendered_source import RenderedSource
        source = RenderedSource(cfg, seed=dist.seed % 100000)
    res = simulate(cfg, sc, source, s.camera, keep_rows=False, disturbance=dist,
                   drag_clamp=lambda x, y: _in_zone(x, y, s))
    if source is not None:
        source.close()
    f = res.summary()["final_pose"]
    return RunResult(i, sc.start, res.docked, res.reason, res.t_end_s, f["x_cm"],
                     wrap_deg(f["heading_deg"] - 90.0), res.retries, [e["event"] for e in res.summary()["events"]])


def error_reason(exc: BaseException) -> str:
    """A run's failure reason for an exception: ``error: <type>: <first line>`` (the whole line)."""
    text = str(exc).strip().splitlines()
    return f"error: {type(exc).__name__}" + (f": {text[0]}" if text else "")


def failed_run(i: int, seed: int, set_d: dict, reason: str) -> RunResult:
    """The record of run ``i`` that raised (or was lost) instead of giving a result: not docked,
    ``reason`` as given, its planned start where the plan itself can be drawn."""
    try:
        start = plan_run(i, seed, EvalSettings(**set_d))[0].start
    except Exception:  # noqa: BLE001 - the settings themselves may be what failed
        start = (math.nan, math.nan, math.nan)
    return RunResult(i, start, False, reason, math.nan, math.nan, math.nan, 0)


def run_one_recorded(args: tuple[int, int, dict, dict]) -> RunResult:
    """:func:`run_one`, an exception recorded as a failed run (one bad run does not end the eval);
    Ctrl-C that lands inside a compiled function (a SystemError caused by it) still ends the eval."""
    try:
        return run_one(args)
    except Exception as exc:  # noqa: BLE001 - any error in a run is that run's failure
        if is_ctrl_c(exc):
            raise
        i, seed, _, set_d = args
        return failed_run(i, seed, set_d, error_reason(exc))


def _worker_signals() -> None:
    """In a worker process: Ctrl-C (SIGINT to the whole process group) is the parent's to handle,
    and SIGTERM (the pool's own way to stop it) ends it quietly, whatever the parent's handler."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def load_kernels(cfg: Config) -> None:
    """Render and detect one frame of a rendered run here, before the workers fork: they then
    inherit the compiled kernels instead of each loading them at once, or, with numba's disk
    cache cold, compiling and saving them at once (numba writes an entry's index and its data
    as two files without a lock, so two processes saving one function could pair them wrongly)."""
    from vdock.sim.pose_refresher import RobotState
    from vdock.sim.rendered_source import RenderedSource

    try:
        source = RenderedSource(cfg, seed=0)
        try:
            source.features(RobotState(0.0, -100.0, math.pi / 2), 0.0, 0.0, cfg.sim.dt_s)
        finally:
            source.close()
    except Exception as exc:  # noqa: BLE001 - each run meets it again and reports it as its failure
        if is_ctrl_c(exc):
            raise


def run_many(cfg: Config, settings: EvalSettings, runs: int, seed: int = 0, jobs: int = 1,
             progress: Optional[Callable[[Iterable], Iterable]] = None,
             on_run: Callable[[RunResult], None] = lambda r: None) -> list[RunResult]:
    """Runs 0..runs-1 in ``jobs`` forked processes, in index order; a run that raises is a failed
    run with an ``error: ...`` reason (see :func:`errors_of`).  ``on_run`` gets each run as it
    finishes (to keep it on disk before the others are done)."""
    cfg_d, set_d = to_dict(cfg), asdict(settings)
    work = [(i, seed, cfg_d, set_d) for i in range(runs)]
    wrap = progress or (lambda it: it)
    jobs = min(jobs, runs)  # no idle workers
    if jobs <= 1:
        return _collect(wrap(map(run_one_recorded, work)), on_run)
    import multiprocessing as mp

    if settings.camera == "rendered":
        load_kernels(cfg)
    ctx = mp.get_context("fork") if hasattr(mp, "get_context") else mp
    with ctx.Pool(jobs, initializer=_worker_signals) as pool:
        chunk = max(1, min(16, runs // (8 * jobs) or 1))
        return _collect(wrap(pool.imap(run_one_recorded, work, chunksize=chunk)), on_run)


def _collect(results: Iterable[RunResult], on_run: Callable[[RunResult], None]) -> list[RunResult]:
    out = []
    for r in results:
        on_run(r)
        out.append(r)
    return out


def errors_of(results: list[RunResult]) -> list[RunResult]:
    """The runs that raised rather than docking or failing for a docking reason."""
    return [r for r in results if (r.reason or "").startswith("error:")]


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    if n == 0:
        return (0.0, 0.0)
    p = k / n
    den = 1 + z * z / n
    c = (p + z * z / (2 * n)) / den
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, c - h), min(1.0, c + h))


def report(results: list[RunResult]) -> dict:
    n = len(results)
    ok = [r for r in results if r.docked]
    lat = np.abs([r.x_cm for r in ok]) if ok else np.array([])
    hd = np.abs([r.heading_err_deg for r in ok]) if ok else np.array([])
    ts = np.array([r.t_s for r in ok]) if ok else np.array([])

    def stats(a: np.ndarray, keys=("median", "p95", "max")) -> dict:
        if len(a) == 0:
            return {k: None for k in keys}
        f = {"median": lambda: float(np.median(a)), "p95": lambda: float(np.percentile(a, 95)),
             "max": lambda: float(np.max(a))}
        return {k: round(f[k](), 4) for k in keys}

    failures: dict[str, int] = {}
    for r in results:
        if not r.docked:
            failures[r.reason or "unknown"] = failures.get(r.reason or "unknown", 0) + 1
    lo, hi = wilson(len(ok), n)
    return {"runs": n, "docked": len(ok), "success_rate": round(len(ok) / n, 5) if n else None,
            "success_rate_ci95": [round(lo, 5), round(hi, 5)],
            "lateral_cm": stats(lat), "heading_deg": stats(hd), "time_s": stats(ts, ("median", "p95")),
            "failures": failures}

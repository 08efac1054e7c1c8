"""`vdock eval --cluster` on a local Dask cluster against the `--jobs` baseline, in one process.

Analytic dockings with 1 px feature noise and 5 % dropped frames (as benchmarks/eval_speed.py).
Each round times, interleaved: run_many with 2 jobs (the baseline) and 1 job, and the same runs on
a cluster of 1 and of 2 worker processes (1 thread each; each cluster warmed up once first),
each started as the README says, `dask scheduler` and `dask worker` in processes of their own
(a LocalCluster's scheduler would share this process, and its GIL, with the in-process baseline).
It checks that every cluster run gives the baseline's results, and prints medians over the rounds,
their ratios to the 2-job baseline, and the per-run overhead that decides how it scales: the
cluster's cost per run on one worker beyond the in-process run, and the scheduler's own cost per
task (no-op tasks), which bounds the number of workers it can keep busy.

    python3 benchmarks/cluster.py [--runs 200] [--rounds 5]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

from vdock.config import Config
from vdock.sim.cluster import Cluster
from vdock.sim.evaluation import EvalSettings, run_many


def _noop(i: int) -> int:
    return i


def _timed(fn) -> tuple[float, object]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def scheduler_cost_s(c: Cluster, tasks: int = 2000) -> float:
    """Wall time per no-op task through the scheduler and back (submit, run, gather)."""
    t, _ = _timed(lambda: c.client.gather(c.client.map(_noop, range(tasks), pure=False)))
    return t / tasks


def _tree_cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process and its live children."""
    import psutil

    root = psutil.Process(pid)
    total = 0.0
    for p in [root, *root.children(recursive=True)]:
        try:
            t = p.cpu_times()
            total += t.user + t.system
        except psutil.NoSuchProcess:
            pass
    return total


@dataclass
class DaskProcesses:
    address: str
    scheduler_pid: int
    workers_pid: int  # ``dask worker``: its nannies, and their worker processes as children

    def cpu_s(self) -> tuple[float, float]:
        """(scheduler, workers with their nannies) CPU seconds so far."""
        return _tree_cpu_s(self.scheduler_pid), _tree_cpu_s(self.workers_pid)


@contextmanager
def dask_cluster(workers: int) -> Iterator[DaskProcesses]:
    """``dask scheduler`` and ``dask worker --nworkers N --nthreads 1`` as child processes."""
    with tempfile.TemporaryDirectory() as tmp:
        info = Path(tmp) / "scheduler.json"
        env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
        quiet = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
        procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                                   "--port", "0", "--no-dashboard", "--scheduler-file", str(info)], **quiet)]
        try:
            while not info.exists():
                time.sleep(0.1)
            time.sleep(0.2)  # written in full
            procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", "--scheduler-file",
                                           str(info), "--nworkers", str(workers), "--nthreads", "1",
                                           "--no-dashboard"], **quiet))
            yield DaskProcesses(json.loads(info.read_text())["address"], procs[0].pid, procs[1].pid)
        finally:
            for p in reversed(procs):
                p.terminate()
                p.wait(timeout=30)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=5)
    a = ap.parse_args()
    cfg, s = Config(), EvalSettings(feature_noise_px=1.0, drop_prob=0.05)
    base = run_many(cfg, s, a.runs, seed=0, jobs=2)
    times: dict[str, list[float]] = {"jobs 2": [], "jobs 1": [], "cluster 1 worker": [], "cluster 2 workers": []}
    cpu: dict[str, list[tuple[float, float, float]]] = {"jobs 1": [], "cluster 1 worker": [],
                                                         "cluster 2 workers": []}
    with dask_cluster(1) as d1, dask_cluster(2) as d2, Cluster(d1.address) as c1, Cluster(d2.address) as c2:
        for c, n in ((c1, 1), (c2, 2)):  # wait for the workers; they import vdock on their first run
            while c.workers() < n:
                time.sleep(0.1)
            assert c.run_many(cfg, s, 8, seed=0) == base[:8]
        for r in range(a.rounds):
            for name, fn, procs in (("jobs 2", lambda: run_many(cfg, s, a.runs, seed=0, jobs=2), None),
                                    ("jobs 1", lambda: run_many(cfg, s, a.runs, seed=0, jobs=1), None),
                                    ("cluster 1 worker", lambda: c1.run_many(cfg, s, a.runs, seed=0), d1),
                                    ("cluster 2 workers", lambda: c2.run_many(cfg, s, a.runs, seed=0), d2)):
                sched0, work0 = procs.cpu_s() if procs else (0.0, 0.0)
                me0 = time.process_time()
                t, res = _timed(fn)
                me = time.process_time() - me0
                sched1, work1 = procs.cpu_s() if procs else (0.0, 0.0)
                assert res == base, f"{name}: results differ from the --jobs 2 run"
                times[name].append(t)
                if name in cpu:  # CPU per run: (this process: the run or the client, scheduler, workers)
                    cpu[name].append((me / a.runs, (sched1 - sched0) / a.runs, (work1 - work0) / a.runs))
            print(f"round {r + 1}: " + ", ".join(f"{k} {v[-1]:.2f} s" for k, v in times.items())
                  + f"  (load {os.getloadavg()[0]:.1f})", flush=True)
        sched = [scheduler_cost_s(c2) for _ in range(3)]
        idle = {}  # CPU seconds per second that the processes burn doing nothing (heartbeats, monitors)
        for k, d in (("cluster 1 worker", d1), ("cluster 2 workers", d2)):
            s0, w0 = d.cpu_s()
            time.sleep(5.0)
            s1, w1 = d.cpu_s()
            idle[k] = ((s1 - s0) / 5.0, (w1 - w0) / 5.0)
    med = {k: statistics.median(v) for k, v in times.items()}
    ref = med["jobs 2"]
    print(f"\n{a.runs} analytic runs, {a.rounds} rounds, results identical to --jobs 2 in every run")
    for k, v in med.items():
        print(f"  {k:18s} median {v:6.2f} s  ({1e3 * v / a.runs:6.1f} ms/run)  {v / ref:.2f}x the --jobs 2 time")
    print(f"  scaling 1 -> 2 workers {med['cluster 1 worker'] / med['cluster 2 workers']:.2f}x "
          f"(--jobs 1 -> 2: {med['jobs 1'] / ref:.2f}x)")
    run_cpu = statistics.median(x[0] for x in cpu["jobs 1"])
    print(f"  CPU per run (median over rounds; not slowed by other load): in-process {1e3 * run_cpu:.1f} ms")
    for k in ("cluster 1 worker", "cluster 2 workers"):
        client, sch, work = (statistics.median(x[j] for x in cpu[k]) for j in range(3))
        over = work + sch + client - run_cpu
        idle_per_run = (idle[k][0] + idle[k][1]) * med[k] / a.runs  # what idling for the run's wall time costs
        print(f"    {k:18s} workers {1e3 * work:.1f} ms, scheduler {1e3 * sch:.2f} ms, client {1e3 * client:.2f} ms:"
              f" overhead {1e3 * over:.2f} ms/run ({100 * over / run_cpu:.0f} %), of which idle processes "
              f"{1e3 * idle_per_run:.2f} ms (workers+nannies {1e3 * idle[k][1]:.0f} ms/s, scheduler "
              f"{1e3 * idle[k][0]:.0f} ms/s); per task {1e3 * (over - idle_per_run):.2f} ms")
    sc = statistics.median(sched)
    print(f"  scheduler round trip per no-op task (median of 3 x 2000) {1e3 * sc:.2f} ms: one scheduler keeps about "
          f"{run_cpu / sc:.0f} workers busy with {1e3 * run_cpu:.0f} ms runs")


if __name__ == "__main__":
    main()

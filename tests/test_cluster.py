"""``vdock eval --cluster`` and ``vdock sweep --cluster`` on a real Dask LocalCluster of 2 worker processes."""

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from clitools import ROOT, cli, cli_here, earlier_run, refused, snapshot
from vdock.config import Config
from vdock.runlog import EVAL_FILES
from vdock.sim.evaluation import EvalSettings, run_many

distributed = pytest.importorskip("distributed")

from vdock.sim.cluster import NEEDS_DASK, Cluster  # noqa: E402

SETTINGS = EvalSettings(feature_noise_px=1.0, drop_prob=0.05, kick_prob=0.5, drag_prob=0.5)


@pytest.fixture(scope="module")
def cluster():
    """2 worker processes (1 thread each) under nannies; none is left when the module ends."""
    import psutil

    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=50) as lc:
        yield lc.scheduler_address
    def alive() -> list:
        return [p for p in psutil.Process().children(recursive=True)
                if p.is_running() and p.status() != psutil.STATUS_ZOMBIE
                and "resource_tracker" not in " ".join(p.cmdline())]  # multiprocessing's, lives as long as pytest

    deadline = time.monotonic() + 10
    while alive() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not alive(), f"processes left behind: {[p.cmdline()[:3] for p in alive()]}"


def _wait_workers(c: Cluster, n: int) -> None:
    deadline = time.monotonic() + 20
    while c.workers() < n and time.monotonic() < deadline:
        time.sleep(0.1)
    assert c.workers() == n


def test_same_results_as_local_with_a_worker_killed_midway(cluster):
    """A worker process is SIGKILLed after the first run finishes: the nanny restarts it, the scheduler
    runs its tasks again, the results are complete and equal to the local run's, and the loss is reported."""
    local = run_many(Config(), SETTINGS, 16, seed=5, jobs=2)
    notes: list[str] = []
    with Cluster(cluster, notify=notes.append) as c:
        _wait_workers(c, 2)
        pids = c.client.run(os.getpid)
        killed: list[int] = []

        def kill_after_first(it):
            for k, item in enumerate(it):
                if k == 0:
                    killed.append(next(iter(pids.values())))
                    os.kill(killed[0], signal.SIGKILL)
                yield item

        got = c.run_many(Config(), SETTINGS, 16, seed=5, progress=kill_after_first)
        deadline = time.monotonic() + 5
        while not any("died running" in n for n in notes) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert got == local
        assert [r.index for r in got] == list(range(16))
        assert any("died running run(s)" in n and "runs them again" in n for n in notes), notes
        _wait_workers(c, 2)  # the nanny brought it back
        assert killed[0] not in c.client.run(os.getpid).values()


def test_a_run_that_raises_is_retried_then_a_failed_run(cluster):
    bad = Config()
    bad.sim.dt_s = -1.0  # past the schema's check: run_one raises on the worker when it loads the config
    notes: list[str] = []
    with Cluster(cluster, retries=1, notify=notes.append) as c:
        got = c.run_many(bad, EvalSettings(), 2, seed=0)
        deadline = time.monotonic() + 5
        while sum("raised on" in n for n in notes) < 4 and time.monotonic() < deadline:
            time.sleep(0.05)
    local = run_many(bad, EvalSettings(), 2, seed=0)
    assert [r.index for r in got] == [0, 1]
    for g, loc in zip(got, local):
        assert not g.docked and g.reason.startswith("error: ConfigError: config sim.dt_s"), g.reason
        assert g.reason == loc.reason and g.start == loc.start
    assert sum("(attempt 1 of 2)" in n and "retrying" in n for n in notes) == 2, notes
    assert sum("(attempt 2 of 2)" in n for n in notes) == 2, notes
    assert sum("failed on the cluster" in n for n in notes) == 2, notes


def test_cli_cluster_matches_jobs(cluster, tmp_path):
    args = ["eval", "--runs", "6", "--seed", "3", "--kicks", "0.5", "--json"]
    a = cli(*args, "--cluster", cluster, "--out", tmp_path / "c")
    b = cli(*args, "--jobs", "2", "--out", tmp_path / "j")
    assert a.returncode == 0 and b.returncode == 0, (a.stderr[-2000:], b.stderr[-2000:])
    assert json.loads(a.stdout) == json.loads(b.stdout)
    assert (tmp_path / "c" / "runs.csv").read_text() == (tmp_path / "j" / "runs.csv").read_text()
    rep = json.loads((tmp_path / "c" / "report.json").read_text())
    assert rep["executor"] == f"cluster {cluster} (2 workers)"


def test_cli_sweep_on_the_cluster_matches_local(cluster, tmp_path):
    args = ["sweep", "--set", "decision.pid_w.kp=0.004,0.006", "--runs", "3", "--seed", "1"]
    a = cli(*args, "--cluster", cluster, "--out", tmp_path / "c")
    b = cli(*args, "--out", tmp_path / "j")
    assert a.returncode == 0 and b.returncode == 0, (a.stderr[-2000:], b.stderr[-2000:])
    ra, rb = (json.loads((tmp_path / d / "results.json").read_text()) for d in ("c", "j"))
    assert [(p["id"], p["report"]) for p in ra["points"]] == [(p["id"], p["report"]) for p in rb["points"]]


def test_bad_addresses_refused_in_one_line(tmp_path, capsys):
    from vdock.cli import main
    from vdock.errors import InputError

    for addr in ("foo://x", "tcp://", "host:notaport", ":8786", "h:99999"):
        with pytest.raises(InputError, match="not a scheduler address"):
            Cluster(addr)
    refused(cli("eval", "--runs", "2", "--cluster", "foo://x", "--out", tmp_path / "o"), "not a scheduler address")
    assert not (tmp_path / "o").exists()
    capsys.readouterr()
    assert main(["eval", "--runs", "2", "--cluster", "tcp://127.0.0.1:1", "--jobs", "2",
                 "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--jobs and --cluster" in err, err


def test_without_dask_one_line():
    code = ("import sys; sys.modules['distributed'] = None\n"  # what an install without the extra sees
            "from vdock.cli import main\n"
            "raise SystemExit(main(['eval', '--runs', '2', '--cluster', 'tcp://127.0.0.1:8786', '--out', 'x']))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    refused(r, NEEDS_DASK)


@contextlib.contextmanager
def dask_processes(workers: int = 1, scheduler_vdock: bool = True, worker_vdock: bool = True):
    """A ``dask scheduler`` and ``dask worker`` processes (each with vdock importable or not); yields
    (address, the scheduler's Popen); every process is killed at the end."""
    # the scheduler takes a free port itself and says it in its scheduler file (a port found free
    # here and given to it could be taken by another process meanwhile)
    sched_file = Path(tempfile.mkdtemp()) / "scheduler.json"
    # without vdock: a vdock on the path that cannot be imported (what a machine without it sees,
    # even where some vdock is in site-packages)
    shim = Path(tempfile.mkdtemp()) / "vdock"
    shim.mkdir()
    (shim / "__init__.py").write_text("raise ModuleNotFoundError(\"No module named 'vdock'\", name='vdock')\n")
    bare = {**os.environ, "PYTHONPATH": str(shim.parent)}

    def start(args, vdock):
        return subprocess.Popen([sys.executable, "-m", *args], cwd="/", stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, env={**bare, "PYTHONPATH": str(ROOT)} if vdock else bare)

    procs = [start(["distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0",
                    "--scheduler-file", str(sched_file), "--no-dashboard"], scheduler_vdock)]
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                address = json.loads(sched_file.read_text())["address"]
                port = int(address.rpartition(":")[2])
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except (OSError, ValueError, KeyError):
                assert time.monotonic() < deadline, "the scheduler did not start"
                time.sleep(0.2)
        procs += [start(["distributed.cli.dask_worker", address, "--nthreads", "1", "--no-nanny",
                         "--no-dashboard"], worker_vdock) for _ in range(workers)]
        with distributed.Client(address, set_as_default=False) as c:
            c.wait_for_workers(workers, timeout=30)
        yield address, procs[0]
    finally:
        for p in procs:
            p.kill()
            p.wait()


def _kill_when_running(address: str, scheduler: subprocess.Popen) -> None:
    """SIGKILL the scheduler as soon as it has a task running on a worker."""
    with distributed.Client(address, set_as_default=False) as c:
        deadline = time.monotonic() + 60
        while not any(c.processing().values()):
            assert time.monotonic() < deadline, "no task started"
            time.sleep(0.1)
    scheduler.kill()


def _lost(r: subprocess.CompletedProcess, address: str) -> None:
    assert r.returncode == 3, (r.returncode, r.stdout[-500:], r.stderr[-2000:])
    assert "Traceback" not in r.stderr and r.stderr.strip().count("\n") == 0, r.stderr
    assert f"lost the cluster at {address}" in r.stderr, r.stderr


@pytest.mark.parametrize("command", ["eval", "sweep"])
def test_scheduler_killed_midway_is_exit_3_and_nothing_stored(tmp_path, command):
    """kill -9 of the scheduler during the runs: one line, exit 3, no report (eval: the earlier run
    in --out stays whole) and no point stored (sweep: a resume recomputes it), never runs counted
    as "cancelled"."""
    args = ["--runs", "3", "--camera", "rendered", "--out", tmp_path / "o"]
    earlier = {}
    if command == "sweep":
        args += ["--set", "decision.pid_w.kp=0.004,0.006"]
    else:
        earlier = earlier_run(tmp_path / "o", EVAL_FILES)
        args.append("--force")
    with dask_processes() as (address, scheduler):
        with subprocess.Popen([sys.executable, "-m", "vdock.cli", command, "--cluster", address, *map(str, args)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              env={**os.environ, "PYTHONPATH": str(ROOT)}) as p:
            _kill_when_running(address, scheduler)
            out, err = p.communicate(timeout=120)
    _lost(subprocess.CompletedProcess(p.args, p.returncode, out, err), address)
    left = {k: v for k, v in snapshot(tmp_path / "o").items() if not k.endswith(".partial")}
    if command == "eval":
        assert left == earlier
    else:
        assert not list((tmp_path / "o").rglob("*.csv")) and not list((tmp_path / "o").glob("points/*.json"))


def test_scheduler_or_workers_without_vdock_refused_in_one_line(tmp_path):
    for where, kw in (("the scheduler", {"scheduler_vdock": False}), ("worker", {"worker_vdock": False})):
        with dask_processes(**kw) as (address, _):
            t0 = time.monotonic()
            r = cli("eval", "--runs", "4", "--cluster", address, "--out", tmp_path / "o")
        assert r.returncode == 3 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr
        assert f"{where}" in r.stderr and "cannot import vdock (ModuleNotFoundError: No module named" in r.stderr
        assert "install vdock (the same version) where" in r.stderr, r.stderr
        assert not (tmp_path / "o").exists() and time.monotonic() - t0 < 20


def test_unusable_addresses_refused_fast_and_without_a_client(tmp_path):
    for addr, needle in (("ucx://127.0.0.1:1", "the scheme ucx:// is not one of"),
                         ("tls://127.0.0.1:1", "the scheme tls:// is not one of"),
                         ("inproc://x", "the scheme inproc:// is not one of"),
                         ("tcp://127.0.0.1:1", "connection refused at 127.0.0.1:1"),
                         ("127.0.0.1:1", "connection refused at 127.0.0.1:1"),
                         ("tcp://no-such-host.invalid:8786", "cannot resolve host no-such-host.invalid")):
        t0 = time.monotonic()
        # a scheme is refused as the address is read (in-process); connecting, real processes
        run = cli_here if needle.startswith("the scheme") else cli
        refused(run("eval", "--runs", "2", "--cluster", addr, "--out", tmp_path / "o"), needle)
        assert time.monotonic() - t0 < 10, addr
    assert not (tmp_path / "o").exists()


def test_no_workers_left_is_said_once():
    """Every worker of a separate scheduler dies mid-run: said once on stderr, the runs wait."""
    notes: list[str] = []
    with dask_processes(workers=1) as (address, _):
        with Cluster(address, notify=notes.append) as c:
            pid = next(iter(c.client.run(os.getpid).values()))

            def kill_worker(it):
                for item in it:
                    os.kill(pid, signal.SIGKILL)
                    deadline = time.monotonic() + 20
                    while not any("no workers left" in n for n in notes) and time.monotonic() < deadline:
                        time.sleep(0.1)
                    raise KeyboardInterrupt  # the remaining runs would wait for a worker forever
                    yield item

            with pytest.raises(KeyboardInterrupt):
                c.run_many(Config(), EvalSettings(), 20, progress=kill_worker)
    assert sum(f"no workers left at {address}: the runs wait for one" in n for n in notes) == 1, notes

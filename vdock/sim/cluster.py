"""``vdock eval --cluster``: the evaluation's runs as tasks on a Dask distributed cluster.

Each run is one task calling :func:`vdock.sim.evaluation.run_one` with the same arguments as a
local run, so a seed gives the same results on any cluster as with ``--jobs``.  Failures are
retried and reported, never lost:

- a run that raises is retried ``retries`` times by Dask (each attempt reported from the worker
  through the event topic ``vdock-eval``); if every attempt raises, it is a failed run with the
  reason ``error: <type>: <message>``;
- a worker that dies (killed, out of memory, its machine gone) takes its running tasks with it;
  the scheduler runs them again elsewhere (the "remove-worker" events say which), and a run that
  kills ``distributed.scheduler.allowed-failures`` + 1 workers is a failed run (``error: KilledWorker``).

The workers need vdock (the same version) and its dependencies importable.
"""

from __future__ import annotations

import sys
import uuid
from dataclasses import asdict
from typing import Callable, Iterable, Optional

from vdock.config import Config, to_dict
from vdock.errors import InputError
from vdock.sim.evaluation import EvalSettings, RunResult, error_reason, failed_run, run_one

NEEDS_DASK = "--cluster needs dask: pip install 'vdock[cluster]'"
EVENT_TOPIC = "vdock-eval"


def _distributed():
    try:
        import distributed
    except ImportError:
        raise InputError(NEEDS_DASK) from None
    return distributed


def _check_address(address: str) -> None:
    """Refuse an address Dask cannot parse before a client is made (a client that fails on its
    address is left half-built and stalls the interpreter's exit)."""
    from distributed.comm.addressing import parse_address, parse_host_port
    from distributed.comm.registry import get_backend

    try:
        scheme, where = parse_address(address, strict=False)
        get_backend(scheme)
        if scheme in ("tcp", "tls", "ws", "wss"):
            host, port = parse_host_port(where)
            if not host or not 0 < int(port) < 65536:
                raise ValueError("a host and a port from 1 to 65535")
    except (ValueError, TypeError) as exc:
        raise InputError(f"--cluster {address}: not a scheduler address ({str(exc).splitlines()[0]}); "
                         f"give tcp://HOST:PORT") from None


def run_task(i: int, seed: int, cfg_d: dict, set_d: dict, tag: str) -> RunResult:
    """One run on a worker; an exception is reported on the event topic, then raised for Dask to retry."""
    try:
        return run_one((i, seed, cfg_d, set_d))
    except Exception as exc:
        try:
            from distributed import get_worker

            w = get_worker()
            w.log_event(EVENT_TOPIC, {"tag": tag, "run": i, "worker": w.address, "error": error_reason(exc)})
        except Exception:  # noqa: BLE001 - reporting must not hide the run's own error
            pass
        raise


class Cluster:
    """A connection to a Dask scheduler that runs evaluations (``with Cluster(address) as c: c.run_many(...)``)."""

    def __init__(self, address: str, retries: int = 2, timeout_s: float = 15.0,
                 notify: Callable[[str], None] = lambda msg: print(msg, file=sys.stderr)):
        distributed = _distributed()
        self.address, self.retries, self.notify = address, retries, notify
        self._tag = ""
        self._keys: dict[str, int] = {}
        self._attempts: dict[int, int] = {}
        _check_address(address)
        try:
            self.client = distributed.Client(address, timeout=f"{timeout_s}s", set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            raise InputError(f"--cluster {address}: cannot reach a Dask scheduler there "
                             f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else 'no answer'})") from None
        self.client.subscribe_topic(EVENT_TOPIC, self._on_run_error)
        self.client.subscribe_topic("all", self._on_cluster_event)

    def workers(self) -> int:
        """The number of workers the scheduler has now."""
        return len(self.client.scheduler_info(n_workers=-1)["workers"])

    # event handlers run in the client's thread: they only report
    def _on_run_error(self, event) -> None:
        _, msg = event
        if isinstance(msg, dict) and msg.get("tag") == self._tag:
            i = msg["run"]
            self._attempts[i] = self._attempts.get(i, 0) + 1
            again = "; retrying" if self._attempts[i] <= self.retries else ""
            self.notify(f"run {i} raised on {msg['worker']} (attempt {self._attempts[i]} of {self.retries + 1}): "
                        f"{msg['error']}{again}")

    def _on_cluster_event(self, event) -> None:
        _, msg = event
        if not isinstance(msg, dict) or msg.get("action") != "remove-worker" or msg.get("expected"):
            return
        lost = sorted(self._keys[k] for k in msg.get("processing-tasks", ()) if k in self._keys)
        if lost:
            self.notify(f"worker {msg.get('worker')} died running run(s) {', '.join(map(str, lost))}: "
                        f"the scheduler runs them again")

    def run_many(self, cfg: Config, settings: EvalSettings, runs: int, seed: int = 0,
                 progress: Optional[Callable[[Iterable], Iterable]] = None) -> list[RunResult]:
        """Runs 0..runs-1 on the cluster, yielded to ``progress`` as they finish; in index order."""
        distributed = _distributed()
        cfg_d, set_d = to_dict(cfg), asdict(settings)
        self._tag = uuid.uuid4().hex[:12]
        keys = [f"vdock-run-{i}-{self._tag}" for i in range(runs)]
        self._keys = {k: i for i, k in enumerate(keys)}
        self._attempts = {}
        if self.workers() == 0:
            self.notify(f"the scheduler at {self.address} has no workers yet: the runs wait for them")
        futures = self.client.map(run_task, range(runs), [seed] * runs, [cfg_d] * runs, [set_d] * runs,
                                  [self._tag] * runs, key=keys, retries=self.retries, pure=False)
        done = distributed.as_completed(futures, with_results=True, raise_errors=False, loop=self.client.loop)
        del futures  # a result is released once read: a worker dying later does not recompute it
        out: dict[int, RunResult] = {}
        wrap = progress or (lambda it: it)
        try:
            for fut, res in wrap(done):
                i = self._keys[fut.key]
                if fut.status == "finished":
                    out[i] = res
                else:  # every attempt raised, or the run killed too many workers
                    exc = fut.exception() if fut.status == "error" else None
                    reason = error_reason(exc) if exc is not None else f"error: {fut.status}"
                    out[i] = failed_run(i, seed, set_d, reason)
                    self.notify(f"run {i} failed on the cluster: {reason}")
                fut.release()
        except BaseException:
            self.client.cancel(list(done.futures), force=True)
            raise
        return [out[i] for i in range(runs)]

    def close(self) -> None:
        for topic in (EVENT_TOPIC, "all"):
            self.client.unsubscribe_topic(topic)
        self.client.close()

    def __enter__(self) -> "Cluster":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

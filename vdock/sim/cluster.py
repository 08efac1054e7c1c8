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

import logging
import sys
import uuid
from dataclasses import asdict
from typing import Callable, Iterable, Optional

from vdock.config import Config, to_dict
from vdock.errors import HardwareError, InputError
from vdock.sim.evaluation import EvalSettings, RunResult, error_reason, failed_run, run_one

NEEDS_DASK = "--cluster needs dask: pip install 'vdock[cluster]'"
EVENT_TOPIC = "vdock-eval"


def _distributed():
    try:
        import distributed
    except ImportError:
        raise InputError(NEEDS_DASK) from None
    return distributed


SCHEMES = ("tcp", "ws", "wss")  # the comms a scheduler reached from here speaks (ucx, tls need more setup)
CONNECT_TIMEOUT_S = 3.0


def _check_address(address: str) -> tuple[str, str, int]:
    """``(address, host, port)`` of a scheduler address (``tcp://``, ``ws://``, ``wss://``, or a bare
    ``HOST:PORT`` read as tcp); anything else is refused before a client is made (a client that fails
    on its address prints tracebacks, is left half-built and stalls the interpreter's exit)."""
    from distributed.comm.addressing import parse_host_port

    scheme, sep, where = address.partition("://")
    if not sep:
        scheme, where = "tcp", address
    try:
        if scheme not in SCHEMES:
            raise ValueError(f"the scheme {scheme}:// is not one of " + ", ".join(f"{s}://" for s in SCHEMES))
        host, port = parse_host_port(where)
        if not host or not 0 < int(port) < 65536:
            raise ValueError("a host and a port from 1 to 65535")
    except (ValueError, TypeError) as exc:
        raise InputError(f"--cluster {address}: not a scheduler address ({str(exc).splitlines()[0]}); "
                         f"give tcp://HOST:PORT") from None
    return f"{scheme}://{where}", host, int(port)


def _reach(address: str, host: str, port: int, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """A plain TCP connection to the scheduler's port first: a wrong host or port is said in one
    line within seconds (Dask's client retries for its whole timeout and then only says "Timed out")."""
    import socket

    try:
        socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError):
        raise InputError(f"--cluster {address}: cannot resolve host {host}") from None
    try:
        socket.create_connection((host, port), timeout=timeout_s).close()
    except ConnectionRefusedError:
        raise InputError(f"--cluster {address}: connection refused at {host}:{port} "
                         f"(no scheduler listens there)") from None
    except (socket.timeout, TimeoutError):
        raise InputError(f"--cluster {address}: no answer from {host}:{port} within {timeout_s:g} s") from None
    except OSError as exc:
        raise InputError(f"--cluster {address}: cannot connect to {host}:{port} "
                         f"({exc.strerror or type(exc).__name__})") from None


def vdock_version() -> str:
    """vdock's version where this runs: called on the scheduler and the workers, it fails there when
    they cannot import vdock (it is sent by reference, ``vdock.sim.cluster.vdock_version``)."""
    from vdock import __version__

    return __version__


def _why(exc: BaseException) -> str:
    """``<type>: <first line>`` of an exception (the one a worker's wrapper holds)."""
    import ast
    import re

    wrapped = re.fullmatch(r"(\w+)\((.*)\)", str(exc), re.S) if type(exc) is Exception else None
    if wrapped:  # a worker's error comes back as Exception('ModuleNotFoundError("No module named ...")')
        try:
            return f"{wrapped[1]}: {ast.literal_eval(wrapped[2])}"
        except (ValueError, SyntaxError):
            pass
    return error_reason(exc).removeprefix("error: ")


def _quiet_dask_logs() -> dict[str, int]:
    """Silence Dask's loggers (each has its own level) below CRITICAL; returns their levels before."""
    names = ["distributed", *(n for n in logging.root.manager.loggerDict if n.startswith("distributed."))]
    levels = {n: logging.getLogger(n).level for n in names}
    for n in names:
        logging.getLogger(n).setLevel(logging.CRITICAL)
    return levels


def _restore_logs(levels: dict[str, int]) -> None:
    for name, level in levels.items():
        logging.getLogger(name).setLevel(level)


class LostCluster(HardwareError):
    """The scheduler went away (or cancelled the runs): no result of this evaluation can be trusted."""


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
        self._workers: set[str] = set()
        self._running = False
        address, host, port = _check_address(address)
        _reach(self.address, host, port)
        # Dask logs every lost connection with a traceback; what matters is said here, in one line
        self._log_levels = _quiet_dask_logs()
        try:
            self.client = distributed.Client(address, timeout=f"{timeout_s}s", set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            _restore_logs(self._log_levels)
            raise InputError(f"--cluster {self.address}: cannot reach a Dask scheduler there "
                             f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else 'no answer'})") from None
        try:
            self._check_vdock()
        except BaseException:
            self.close()
            raise
        self.client.subscribe_topic(EVENT_TOPIC, self._on_run_error)
        self.client.subscribe_topic("all", self._on_cluster_event)

    def _check_vdock(self) -> None:
        """Refuse a scheduler or workers that cannot import vdock (each task would fail on them
        with a bare "Error during deserialization"); say when their version differs from this one."""
        from vdock import __version__

        fix = "install vdock (the same version) where {}"
        try:
            theirs = {"the scheduler": self.client.run_on_scheduler(vdock_version)}
        except Exception as exc:  # noqa: BLE001 - it failed on the scheduler: its type names the cause
            raise HardwareError(f"--cluster {self.address}: the scheduler cannot import vdock "
                                f"({_why(exc)}): {fix.format('the scheduler runs')}") from None
        for worker, got in self.client.run(vdock_version, on_error="return").items():
            if isinstance(got, BaseException):
                raise HardwareError(f"--cluster {self.address}: worker {worker} cannot import vdock "
                                    f"({_why(got)}): {fix.format('the workers run')}")
            theirs[f"worker {worker}"] = got
        other = {k: v for k, v in theirs.items() if v != __version__}
        if other:
            self.notify(f"vdock {__version__} here, but " + ", ".join(f"{v} on {k}" for k, v in other.items())
                        + ": results may differ from a local run")

    def workers(self) -> int:
        """The number of workers the scheduler has now."""
        self._check_alive()
        return len(self.client.scheduler_info(n_workers=-1).get("workers", {}))

    def _lost(self, why: object) -> LostCluster:
        text = str(why).strip().splitlines()
        return LostCluster(f"lost the cluster at {self.address}: "
                           + (text[0] if text else type(why).__name__))

    def _check_alive(self) -> None:
        if self.client.status not in ("running", "connecting", "newly-created"):
            raise self._lost(f"the client is {self.client.status} (the scheduler is gone)")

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
        if not isinstance(msg, dict):
            return
        if msg.get("action") == "add-worker":
            self._workers.add(msg.get("worker"))
            return
        if msg.get("action") != "remove-worker":
            return
        had = bool(self._workers)
        self._workers.discard(msg.get("worker"))
        lost = sorted(self._keys[k] for k in msg.get("processing-tasks", ()) if k in self._keys)
        if lost and not msg.get("expected"):
            self.notify(f"worker {msg.get('worker')} died running run(s) {', '.join(map(str, lost))}: "
                        f"the scheduler runs them again")
        if had and not self._workers and self._running:
            self.notify(f"no workers left at {self.address}: the runs wait for one")

    def run_many(self, cfg: Config, settings: EvalSettings, runs: int, seed: int = 0,
                 progress: Optional[Callable[[Iterable], Iterable]] = None,
                 on_run: Callable[[RunResult], None] = lambda r: None) -> list[RunResult]:
        """Runs 0..runs-1 on the cluster, yielded to ``progress`` and given to ``on_run`` as they
        finish; in index order.  A run that raised on every attempt is a failed run; a lost
        scheduler raises :class:`LostCluster`."""
        from concurrent.futures import CancelledError

        distributed = _distributed()
        cfg_d, set_d = to_dict(cfg), asdict(settings)
        self._tag = uuid.uuid4().hex[:12]
        keys = [f"vdock-run-{i}-{self._tag}" for i in range(runs)]
        self._keys = {k: i for i, k in enumerate(keys)}
        self._attempts = {}
        self._workers = set(self.client.scheduler_info(n_workers=-1).get("workers", {}))
        if not self._workers:
            self.notify(f"the scheduler at {self.address} has no workers yet: the runs wait for them")
        futures = self.client.map(run_task, range(runs), [seed] * runs, [cfg_d] * runs, [set_d] * runs,
                                  [self._tag] * runs, key=keys, retries=self.retries, pure=False)
        done = distributed.as_completed(futures, with_results=True, raise_errors=False, loop=self.client.loop)
        del futures  # a result is released once read: a worker dying later does not recompute it
        out: dict[int, RunResult] = {}
        wrap = progress or (lambda it: it)
        self._running = True
        try:
            for fut, res in wrap(done):
                i = self._keys[fut.key]
                if fut.status == "finished":
                    out[i] = res
                elif fut.status == "error":  # every attempt raised, or the run killed too many workers
                    exc = fut.exception()
                    if isinstance(exc, (CancelledError, distributed.comm.CommClosedError)):
                        raise self._lost(f"run {i}: {type(exc).__name__}")
                    out[i] = failed_run(i, seed, set_d, error_reason(exc))
                    self.notify(f"run {i} failed on the cluster: {out[i].reason}")
                else:  # cancelled or lost: not the run's doing
                    self._check_alive()
                    raise self._lost(f"run {i} was {fut.status} by the scheduler")
                fut.release()
                on_run(out[i])
        except (CancelledError, OSError, distributed.comm.CommClosedError,
                distributed.client.ClosedClientError) as exc:
            raise self._lost(f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__) from None
        except BaseException:
            try:
                self.client.cancel(list(done.futures), force=True)
            except Exception:  # noqa: BLE001 - the scheduler may be gone: the first error is the one to say
                pass
            raise
        finally:
            self._running = False
        return [out[i] for i in range(runs)]

    def close(self) -> None:
        """Disconnect (quietly when the scheduler is already gone)."""
        try:
            for topic in (EVENT_TOPIC, "all"):
                self.client.unsubscribe_topic(topic)
            self.client.close(timeout=5)
        except Exception:  # noqa: BLE001 - a lost scheduler has been said already
            pass
        finally:
            _restore_logs(self._log_levels)

    def __enter__(self) -> "Cluster":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

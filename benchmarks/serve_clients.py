"""Loop latency of `vdock serve` at 30 Hz with and without stream clients, in one run.

The sim backend (rendered camera, real detector and tracker), real clock, a
docking in progress from Simulation I's start.  First ``--seconds`` with no
client, then the same with ``--clients`` clients each streaming the status
(Server-Sent Events) and the annotated camera (MJPEG) over loopback.  The
clients run in another process, as they would on other machines.

    python3 benchmarks/serve_clients.py [--clients 20] [--seconds 10]
"""

from __future__ import annotations

import argparse
import asyncio
import multiprocessing as mp
import sys
import time

import numpy as np

from vdock.commands.serve_cmd import SWITCH_INTERVAL_S
from vdock.config import Config
from vdock.runtime import RealClock
from vdock.serve.app import ServerThread, make_app
from vdock.serve.service import DockingService
from vdock.sim.scenario import builtin
from vdock.sim.world import SimBaseDevice, SimCamera, SimServoDevice, World


def _clients(url: str, n: int, seconds: float, out) -> None:
    """``n`` clients, each with a status stream and a camera stream, for ``seconds``."""
    import aiohttp

    async def stream(http, path: str, marker: bytes, counts: list, k: int) -> None:
        async with http.get(url + path) as r:
            assert r.status == 200, r.status
            async for chunk in r.content.iter_any():
                counts[k] += chunk.count(marker)

    async def main() -> tuple[list, list]:
        status, frames = [0] * n, [0] * n
        async with aiohttp.ClientSession(connector=aiohttp.TCPConnector(limit=0)) as http:
            tasks = [asyncio.create_task(stream(http, "/api/status/stream", b"data: ", status, k)) for k in range(n)]
            tasks += [asyncio.create_task(stream(http, "/api/camera.mjpg", b"--frame\r\n", frames, k))
                      for k in range(n)]
            await asyncio.sleep(seconds)
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
        return status, frames

    out.put(asyncio.run(main()))


def _phase(service: DockingService, seconds: float) -> tuple[np.ndarray, int, int]:
    rep = service.loop.report
    m0, c0 = rep.deadline_misses, service.seq
    time.sleep(seconds)
    cycles = service.seq - c0
    return np.array(list(rep.latency_ms)[-cycles:]), rep.deadline_misses - m0, cycles  # no fault: one per cycle


def _line(name: str, lat: np.ndarray, misses: int, cycles: int, seconds: float) -> str:
    return (f"{name:>11}: {cycles} cycles ({cycles / seconds:.1f} Hz), latency p50 {np.median(lat):.2f} ms, "
            f"p99 {np.percentile(lat, 99):.2f} ms, max {lat.max():.2f} ms; deadline misses {misses}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--clients", type=int, default=20)
    ap.add_argument("--seconds", type=float, default=10.0)
    a = ap.parse_args()
    cfg = Config()
    cfg.runtime.rate_hz = 30.0
    cfg.serve.max_stream_clients = 2 * a.clients + 2
    w = World(cfg, builtin("sim1"))
    service = DockingService(cfg, SimCamera(w), SimServoDevice(w), SimBaseDevice(w), RealClock(), w.advance)
    server = ServerThread(make_app(service, None), "127.0.0.1", 0)
    url = f"http://127.0.0.1:{server.start()}"
    sys.setswitchinterval(SWITCH_INTERVAL_S)  # as `vdock serve` does
    service.start()
    time.sleep(3.0)  # compile and warm up
    service.dock("benchmark")
    time.sleep(1.0)
    alone = _phase(service, a.seconds)
    q: mp.Queue = mp.get_context("spawn").Queue()
    proc = mp.get_context("spawn").Process(target=_clients, args=(url, a.clients, a.seconds + 2.0, q))
    proc.start()
    time.sleep(2.0)  # connected and streaming
    with_clients = _phase(service, a.seconds)
    status, frames = q.get(timeout=60)
    proc.join()
    state = service.status()["state"]
    server.stop()
    service.close()
    print(_line("no client", *alone, a.seconds))
    print(_line(f"{a.clients} clients", *with_clients, a.seconds))
    span = a.seconds + 2.0
    print(f"each client got status {min(status) / span:.1f}-{max(status) / span:.1f}/s and camera "
          f"{min(frames) / span:.1f}-{max(frames) / span:.1f} frames/s; state at the end: {state}")
    print("target at 30 Hz: latency p99 <= 5 ms, no deadline misses, with and without clients")


if __name__ == "__main__":
    main()

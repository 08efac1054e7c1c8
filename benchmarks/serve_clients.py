"""Loop latency of `vdock serve` at 30 Hz with and without stream clients, in one run.

The sim backend (rendered camera, real detector and tracker), real clock, a
docking in progress from Simulation I's start.  First ``--seconds`` with no
client, then the same with ``--clients`` clients each streaming the status
(Server-Sent Events) and the annotated camera (MJPEG) over loopback, then the same with a flood of requests
(bursts of 1000 status, snapshot, refused dock and unknown-path requests: the
unit test's flood, kept up).  The clients run in another process, as they would
on other machines.  Besides the
latency (which on a shared machine also measures its load), the CPU time of
the loop's thread and of the rest of the process (server, JPEG encoding) per
cycle, which does not depend on the load.

    python3 benchmarks/serve_clients.py [--clients 20] [--seconds 10]
"""

from __future__ import annotations

import argparse
import asyncio
import math
import multiprocessing as mp
import os
import sys
import time

import numpy as np

from vdock.commands.serve_cmd import SWITCH_INTERVAL_S
from vdock.config import Config
from vdock.runtime import RealClock, settle_heap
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


FLOOD = [("GET", "/api/status"), ("GET", "/api/camera.jpg"), ("POST", "/api/dock"), ("GET", "/api/openapi.json"),
         ("POST", "/api/nope")]  # no cancel: the docking goes on


def _flood(url: str, seconds: float, out) -> None:
    """Bursts of 1000 requests (50 connections) one after another for ``seconds``; puts the count."""
    import aiohttp

    async def main() -> int:
        done = 0
        t_end = time.monotonic() + seconds
        async with aiohttp.ClientSession(connector=aiohttp.TCPConnector(limit=50)) as http:
            async def one(k: int) -> None:
                method, path = FLOOD[k % len(FLOOD)]
                async with http.request(method, url + path) as r:
                    await r.read()
            while time.monotonic() < t_end:
                await asyncio.gather(*(one(k) for k in range(1000)))
                done += 1000
        return done

    out.put(asyncio.run(main()))


def _cpu_s() -> dict[int, float]:
    """CPU seconds (user + system) of each of this process's threads, by native id."""
    tick = os.sysconf("SC_CLK_TCK")
    out = {}
    for tid in os.listdir("/proc/self/task"):
        with open(f"/proc/self/task/{tid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        out[int(tid)] = (int(fields[11]) + int(fields[12])) / tick
    return out


def _phase(service: DockingService, seconds: float) -> tuple:
    rep = service.loop.report
    m0, c0, cpu0 = rep.deadline_misses, service.seq, _cpu_s()
    time.sleep(seconds)
    cycles, cpu1 = service.seq - c0, _cpu_s()
    loop_id = service.thread.native_id
    loop_cpu = cpu1.get(loop_id, 0.0) - cpu0.get(loop_id, 0.0)
    rest_cpu = sum(v - cpu0.get(k, 0.0) for k, v in cpu1.items() if k != loop_id)
    lat = np.array(list(rep.latency_ms)[-cycles:])  # no fault: one per cycle
    return lat, rep.deadline_misses - m0, cycles, 1e3 * loop_cpu / cycles, 1e3 * rest_cpu / cycles


def _line(name: str, lat: np.ndarray, misses: int, cycles: int, loop_ms: float, rest_ms: float,
          seconds: float) -> str:
    return (f"{name:>11}: {cycles} cycles ({cycles / seconds:.1f} Hz), latency p50 {np.median(lat):.2f} ms, "
            f"p99 {np.percentile(lat, 99):.2f} ms, max {lat.max():.2f} ms; deadline misses {misses}; CPU per cycle: "
            f"loop thread {loop_ms:.1f} ms (rendering included), the rest of the process {rest_ms:.1f} ms")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--clients", type=int, default=20)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--no-settle", action="store_true", help="leave the startup heap to the collector")
    a = ap.parse_args()
    if not (math.isfinite(a.seconds) and 0 < a.seconds <= 3600) or not 1 <= a.clients <= 500:
        ap.error(f"--seconds {a.seconds:g} (0-3600) and --clients {a.clients} (1-500)")
    cfg = Config()
    cfg.runtime.rate_hz = 30.0
    cfg.serve.max_stream_clients = 2 * a.clients + 2
    w = World(cfg, builtin("sim1"))
    service = DockingService(cfg, SimCamera(w), SimServoDevice(w), SimBaseDevice(w), RealClock(), w.advance)
    server = ServerThread(make_app(service, None), "127.0.0.1", 0)
    url = f"http://127.0.0.1:{server.start()}"
    sys.setswitchinterval(SWITCH_INTERVAL_S)  # as `vdock serve` does
    if not a.no_settle:
        settle_heap()  # as `vdock serve` does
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
    proc = mp.get_context("spawn").Process(target=_flood, args=(url, a.seconds + 1.0, q))
    proc.start()
    time.sleep(1.0)  # started
    flooded = _phase(service, a.seconds)
    requests = q.get(timeout=120)
    proc.join()
    state = service.status()["state"]
    server.stop()
    service.close()
    print(_line("no client", *alone, a.seconds))
    print(_line(f"{a.clients} clients", *with_clients, a.seconds))
    span = a.seconds + 2.0
    print(f"each client got status {min(status) / span:.1f}-{max(status) / span:.1f}/s and camera "
          f"{min(frames) / span:.1f}-{max(frames) / span:.1f} frames/s; state at the end: {state}")
    print(_line("flood", *flooded, a.seconds))
    print(f"flood: {requests} requests in bursts of 1000 ({requests / (a.seconds + 1.0):.0f}/s)")
    print("target at 30 Hz: latency p99 <= 5 ms, no deadline misses, with and without clients")


if __name__ == "__main__":
    main()

"""Frame-in to command-out latency and period jitter of the runtime loop, at 30 Hz,
real clock, sim backend (rendered camera, real detector and tracker).

Rendering the frame is the camera's job and is outside the measured window.
The baseline is the same loop at the paper's 10 Hz in the same process.  Then
the 30 Hz loop again with telemetry: an MCAP recording and the live view with
a Foxglove WebSocket client (another process) subscribed to every channel; the
time the loop spends handing each cycle to telemetry (after the command is
out) is reported too, and what a minute of recording costs on disk.

    python3 benchmarks/loop_latency.py [--seconds 20]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from vdock.config import Config
from vdock.runtime import RealClock, RuntimeLoop
from vdock.sim.scenario import builtin
from vdock.sim.world import SimBaseDevice, SimCamera, SimServoDevice, World
from vdock.telemetry import Sinks, open_sinks
from vdock.telemetry.live import LiveServer


class TimedSink:
    """A sink that times the sink it wraps (the loop's cost of telemetry per cycle)."""

    def __init__(self, sink):
        self.sink, self.ms = sink, []

    def cycle(self, c) -> None:
        t = time.perf_counter()
        self.sink.cycle(c)
        self.ms.append(1e3 * (time.perf_counter() - t))

    def close(self) -> None:
        self.sink.close()


def client(port: int, seconds: float) -> None:
    """A Foxglove client: subscribe to every channel, read until the server closes; print counts."""
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    with connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.websocket.v1"], max_size=None) as ws:
        chans, subs, counts, nbytes = {}, {}, {}, 0
        end = time.monotonic() + seconds + 30
        print("connected", flush=True)
        try:
            while time.monotonic() < end:
                msg = ws.recv(timeout=5)
                if isinstance(msg, str):
                    op = json.loads(msg)
                    if op["op"] == "advertise":
                        new = [c for c in op["channels"] if c["id"] not in chans]
                        chans.update({c["id"]: c for c in new})
                        req = [{"id": len(subs) + k + 1, "channelId": c["id"]} for k, c in enumerate(new)]
                        subs.update({r["id"]: chans[r["channelId"]]["topic"] for r in req})
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": req}))
                else:
                    topic = subs[int.from_bytes(msg[1:5], "little")]
                    counts[topic] = counts.get(topic, 0) + 1
                    nbytes += len(msg)
        except (ConnectionClosed, TimeoutError):
            pass
    print(json.dumps({"counts": counts, "bytes": nbytes}), flush=True)


def run(rate_hz: float, seconds: float, telemetry: bool = False) -> dict:
    cfg = Config()
    cfg.runtime.rate_hz = rate_hz
    w = World(cfg, builtin("sim1"))
    sink = proc = None
    out: dict = {}
    if telemetry:
        rec = Path(tempfile.mkdtemp()) / "bench.mcap"
        sinks = open_sinks(cfg, record=str(rec), live="127.0.0.1:0", realtime=True)
        live = next(s for s in sinks.sink.sinks if isinstance(s, LiveServer))
        proc = subprocess.Popen([sys.executable, __file__, "--client", str(live.port), "--seconds", str(seconds)],
                                stdout=subprocess.PIPE, text=True)
        assert proc.stdout.readline().strip() == "connected"
        sink = TimedSink(sinks)
    loop = RuntimeLoop(cfg, SimCamera(w), SimServoDevice(w), SimBaseDevice(w), RealClock(), None, w.advance, sink=sink)
    rep = loop.run(max_time_s=seconds)  # the client subscribes as the first cycle advertises the channels
    out.update(lat=np.array(rep.latency_ms), per=np.array(rep.period_ms), miss=rep.deadline_misses, n=rep.cycles)
    if telemetry:
        got = json.loads(proc.communicate(timeout=60)[0].strip().splitlines()[-1])
        out.update(sink_ms=np.array(sink.ms), client=got, dropped=sinks.dropped, mb_per_min=rec.stat().st_size / 1e6 / len(sink.ms) * rate_hz * 60)
        os.remove(rec)
    return out


def _line(label: str, r: dict, hz: float) -> str:
    lat, per = r["lat"], r["per"]
    jit = per - 1e3 / hz
    return (f"{label}, {r['n']} cycles: latency p50 {np.median(lat):.2f} ms, p99 {np.percentile(lat, 99):.2f} ms, "
            f"max {lat.max():.2f} ms; period {np.median(per):.2f} ms, jitter p99 {np.percentile(np.abs(jit), 99):.2f} ms;"
            f" deadline misses {r['miss']}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--client", type=int, metavar="PORT", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.client:
        return client(a.client, a.seconds)
    for hz in (30.0, 10.0):
        print(_line(f"{hz:.0f} Hz", run(hz, a.seconds), hz))
    r = run(30.0, a.seconds, telemetry=True)
    print(_line("30 Hz + MCAP recording + live client", r, 30.0))
    sk, c = r["sink_ms"], r["client"]
    print(f"  handing a cycle to telemetry (after the command is out): median {np.median(sk):.3f} ms, "
          f"p99 {np.percentile(sk, 99):.3f} ms; cycles dropped by telemetry {r['dropped']}")
    print(f"  live client received {c['counts'].get('/camera/image', 0)} images, "
          f"{c['counts'].get('/control/state', 0)} states, {c['bytes'] / 1e6:.0f} MB; "
          f"recording {r['mb_per_min']:.0f} MB per minute at 30 Hz")
    print("target at 30 Hz: latency p99 <= 5 ms, no deadline misses")


if __name__ == "__main__":
    main()

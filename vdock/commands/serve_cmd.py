"""``vdock serve``: the docking service, its HTTP JSON API and the browser console."""

from __future__ import annotations

import signal
import sys
import threading

from vdock import config
from vdock.argtypes import MAX_SPEED_FACTOR, address, number, path
from vdock.errors import InputError

SWITCH_INTERVAL_S = 0.0005


def add_parser(sub, add_config, triple) -> None:
    p = sub.add_parser("serve", help="a docking service: HTTP JSON API and browser console, idle until asked")
    p.add_argument("--backend", choices=["hardware", "sim", "hil"], default="hardware",
                   help="as for `vdock run`: hardware, sim (the simulated robot) or hil")
    p.add_argument("--scenario", type=path, default="sim1",
                   help="with --backend sim/hil: where the simulated robot starts")
    p.add_argument("--bind", type=address, metavar="HOST:PORT",
                   help="listen here (default serve.bind, 127.0.0.1:8080); "
                   "any address but loopback needs serve.token or VDOCK_SERVE_TOKEN")
    p.add_argument("--speed", type=number(gt=0, hi=MAX_SPEED_FACTOR), default=1.0, metavar="X",
                   help="with --backend sim/hil: simulated time runs X times real time")
    add_config(p)


def run(args) -> int:
    from vdock.commands.run_cmd import odometry_contact, open_backend
    from vdock.runtime import RealClock, ScaledClock, settle_heap
    from vdock.serve.app import ServerThread, make_app
    from vdock.serve.security import parse_bind, resolve_token
    from vdock.serve.service import DockingService

    cfg = config.load(args.config)
    bind = parse_bind(args.bind, "--bind") if args.bind is not None else parse_bind(cfg.serve.bind, "serve.bind")
    token = resolve_token(cfg.serve.token, bind)
    if args.speed != 1.0 and args.backend == "hardware":
        raise InputError("--speed is for --backend sim or hil: a real robot lives in real time")
    world, emulators, (camera, servo, base) = open_backend(cfg, args.backend, args.scenario)
    clock = ScaledClock(args.speed) if args.speed != 1.0 else RealClock()
    service = DockingService(cfg, camera, servo, base, clock, world.advance if world else None,
                             odometry_contact(cfg), tuple(emulators))
    server = ServerThread(make_app(service, token), bind.host, bind.port)
    try:
        port = server.start()
    except OSError as exc:
        service.close()
        raise InputError(f"bind {bind.host}:{bind.port}: {exc.strerror or exc}") from None
    # the server's thread hands the interpreter back to the loop's within 0.5 ms, not the default 5 ms
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    settle_heap()
    service.start()
    done = threading.Event()
    got: list[int] = []

    def on_signal(signum, frame):
        service.stop("signal")  # the base first
        got.append(signum)
        done.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    print(f"vdock serve: {args.backend}; servo {servo.describe()}; base {base.describe()}; "
          f"camera {camera.describe()}; console at {bind.url(port)}", file=sys.stderr, flush=True)
    try:
        while not done.wait(0.5):
            pass
    finally:
        server.stop()
        service.close()
    if got and got[0] == signal.SIGINT:  # Ctrl-C: exit 130 as every command; SIGTERM (a service manager
        print("vdock serve: interrupted; stopped, base at zero", file=sys.stderr)  # asking it to stop): 0
        return 130
    print("vdock serve: stopped, base at zero", file=sys.stderr)
    return 0

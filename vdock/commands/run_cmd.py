"""``vdock run``: dock through the real-time loop, on the robot or on the simulated robot."""

from __future__ import annotations

import statistics
import sys

from vdock import config
from vdock.argtypes import number, path
from vdock.drivers.interfaces import DeviceError
from vdock.errors import HardwareError, with_kept
from vdock.fileio import RunFolder, add_force, check_run_dir
from vdock.runlog import RUN_FILES, write_json


def add_parser(sub, add_config, triple) -> None:
    p = sub.add_parser("run", help="dock through the real-time loop (hardware or the simulated robot)")
    p.add_argument("--backend", choices=["hardware", "sim", "hil"], default="hardware",
                   help="hardware; sim (the simulated robot); hil (the real drivers talking to emulated "
                        "devices that move the simulated robot)")
    p.add_argument("--scenario", type=path, default="sim1",
                   help="with --backend sim/hil: sim1, sim2 or a scenario file")
    p.add_argument("--out", type=path, default="runs/run", metavar="DIR")
    p.add_argument("--fast", action="store_true", help="with --backend sim: a stepped clock, as fast as it can")
    p.add_argument("--max-time", type=number(gt=0, hi=86400), default=600.0, metavar="S", help="give up after S seconds")
    from vdock.telemetry import add_arguments

    add_arguments(p)
    add_force(p)
    add_config(p)
    q = sub.add_parser("hw", help="hardware tools")
    hs = q.add_subparsers(dest="hw_command", metavar="SUBCOMMAND")
    hs.required = True
    c = hs.add_parser("check", help="probe servo, base and camera; one line per device")
    add_config(c)


def open_devices(cfg, world=None):
    from vdock.drivers import make_base, make_camera, make_servo

    opened = []
    try:
        servo = make_servo(cfg, world)
        opened.append(servo)
        base = make_base(cfg, world)
        opened.append(base)
        camera = make_camera(cfg, world)
        opened.append(camera)
    except DeviceError as exc:
        for d in opened:
            d.close()
        raise HardwareError(str(exc)) from None
    return camera, servo, base


def wait_ready(cfg, camera, base) -> None:
    """Before the loop: a device base must send feedback and a camera give a frame of the
    configured size. One that does not is a device failure (exit 3), not a failed docking."""
    from vdock.commands.hw_check import await_feedback, await_frame

    try:
        if cfg.base.protocol != "sim":
            await_feedback(base, 0.5)
        if cfg.camera.source != "sim":
            await_frame(cfg, camera, 2.0)
    except DeviceError as exc:
        raise HardwareError(str(exc)) from None


def start_emulators(cfg, world) -> list:
    """Emulated devices for the configured protocols, moving ``world``; points the config at them.

    Every run drives the real drivers: a servo or base left at ``sim`` (the default) is emulated
    as a Dynamixel and an AgileX, and a ``dbc`` base (whose DBC has no emulator) as an AgileX;
    each substitution is said on stderr."""
    from vdock.sim.emulators import AgileXEmulator, DynamixelEmulator, MaestroEmulator

    emus: list = []
    sv, bs = cfg.servo, cfg.base
    if sv.protocol not in ("dynamixel2", "maestro"):
        print(f"vdock run: hil: servo.protocol {sv.protocol}: emulating a Dynamixel (protocol 2.0)", file=sys.stderr)
        sv.protocol = "dynamixel2"
    if sv.protocol == "dynamixel2":
        emus.append(DynamixelEmulator(sv.id, world, sv.zero_offset_deg, sv.direction))
    else:
        emus.append(MaestroEmulator(sv.id, world, sv.maestro_center_us, sv.maestro_us_per_deg, sv.direction))
    sv.port = emus[-1].port
    if bs.protocol != "agilex":
        why = "the DBC base has no emulator" if bs.protocol == "dbc" else f"base.protocol {bs.protocol}"
        print(f"vdock run: hil: {why}: emulating an AgileX base on a virtual CAN bus", file=sys.stderr)
        bs.protocol = "agilex"
    import uuid
    bs.interface, bs.channel = "virtual", f"vdock-hil-{uuid.uuid4().hex[:8]}"
    emus.append(AgileXEmulator("virtual", bs.channel, world, model=bs.model))
    return emus


def open_backend(cfg, backend: str, scenario: str):
    """The devices of ``backend`` (hardware, sim or hil): (world or None, emulators, (camera, servo, base));
    sim and hil point ``cfg`` at the simulated robot."""
    world, emulators = None, []
    if backend in ("sim", "hil"):
        from vdock.sim import scenario as scen
        from vdock.sim.world import World

        from vdock.sim.runner import check_scenario

        sc = scen.load(scenario)
        check_scenario(cfg, sc, f"the start of scenario {scenario}")
        world = World(cfg, sc)
        cfg.camera.source = "sim"
        if backend == "sim":
            cfg.servo.protocol, cfg.base.protocol = "sim", "sim"
        else:
            emulators = start_emulators(cfg, world)
    try:
        return world, emulators, open_devices(cfg, world)
    except HardwareError:
        for e in emulators:
            e.close()
        raise


def odometry_contact(cfg) -> bool:
    """No contact signal on this base: docking is confirmed by driving R_g past the gate."""
    return cfg.base.contact_signal == "none" or (cfg.base.protocol == "dbc" and not cfg.base.contact_signal)


def run(args) -> int:
    if args.command == "hw":
        from vdock.commands.hw_check import run_check
        return run_check(args)
    from vdock.runtime import RealClock, RuntimeLoop, SteppedClock, settle_heap

    cfg = config.load(args.config)
    inputs = (args.config, args.scenario)
    check_run_dir(args.out, "--out", args.force, RUN_FILES, inputs)
    if args.record:
        from vdock.telemetry.mcap_file import recording_path
        recording_path(args.record, args.force, inputs)  # before any device is opened
    out = RunFolder(args.out, "--out", RUN_FILES)  # the earlier run stays until this one is done (commit)
    world, emulators, (camera, servo, base) = open_backend(cfg, args.backend, args.scenario)
    try:
        wait_ready(cfg, camera, base)
    except (HardwareError, KeyboardInterrupt):
        for d in (camera, servo, base, *emulators):
            d.close()
        raise
    clock = SteppedClock() if (args.fast and world is not None) else RealClock()
    odo = odometry_contact(cfg)
    from vdock.telemetry import WithTruePose, sinks_from_args

    try:
        sink = sinks_from_args(cfg, args, f"vdock run --backend {args.backend}",
                               realtime=isinstance(clock, RealClock))
    except BaseException:
        for d in (camera, servo, base, *emulators):
            d.close()
        raise
    if sink is not None and world is not None:
        sink = WithTruePose(sink, lambda: (world.robot.x_cm, world.robot.y_cm, world.robot.heading_rad))
    loop = RuntimeLoop(cfg, camera, servo, base, clock, out.partial("log.csv"), world.advance if world else None,
                       odometry_contact=odo, sink=sink)
    loop.install_signal_handlers()
    if isinstance(clock, RealClock):
        settle_heap()  # no collector pause of the startup heap in a real-time cycle
    print(f"vdock run: {args.backend}; servo {servo.describe()}; base {base.describe()}; "
          f"camera {camera.describe()}", file=sys.stderr)
    try:
        with out:  # (a run that fails keeps what it logged, said in its line; an empty log is not kept)
            rep = loop.run(args.max_time)
    finally:
        for d in (camera, servo, base, *emulators):
            d.close()
    lat = sorted(rep.latency_ms)
    summ = {"docked": rep.docked, "reason": rep.reason, "detail": rep.detail, "cycles": rep.cycles,
            "faults": [{"t_s": t, "cause": c} for t, c in rep.faults],
            "warnings": [{"t_s": t, "warning": w} for t, w in rep.warnings], "deadline_misses": rep.deadline_misses,
            "latency_ms": {"p50": round(statistics.median(lat), 3) if lat else None,
                           "p99": round(lat[min(len(lat) - 1, int(0.99 * len(lat)))], 3) if lat else None},
            "states": [{"state": s, "t_start_s": t} for s, t in rep.states], "interrupted": rep.interrupted}
    with out:
        write_json(out.new / "summary.json", summ)
        out.commit(RUN_FILES)
    for t, c in rep.faults:
        print(f"fault at {t:.2f} s: {c}", file=sys.stderr)
    for t, w in rep.warnings:
        print(f"warning at {t:.2f} s: {w}", file=sys.stderr)
    if rep.docked:
        verdict = "docked"
    elif rep.interrupted:  # (with where an interrupted recording is kept: keep_note)
        verdict = with_kept("interrupted (SIGINT/SIGTERM): base stopped, not docked")
    else:
        verdict = f"NOT docked: {rep.reason} ({rep.detail})"
    print(f"{verdict}; {rep.cycles} cycles, latency p50 {summ['latency_ms']['p50']} ms, "
          f"p99 {summ['latency_ms']['p99']} ms, {rep.deadline_misses} deadline misses; wrote {out}")
    return rep.exit_code

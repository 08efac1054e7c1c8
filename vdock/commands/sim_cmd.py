"""``vdock sim``: one simulated docking; prints the state timeline, writes log, summary, plots."""

from __future__ import annotations

import sys
from contextlib import ExitStack

from vdock import config
from vdock.errors import InputError
from vdock.errors import noted
from vdock.fileio import RunFolder, atomic_path, check_output, check_run_dir
from vdock.runlog import SIM_FILES, CsvLog, write_json
from vdock.sim import scenario as scen
from vdock.sim.runner import LOG_FIELDS, SimResult, simulate


def print_timeline(res: SimResult, out=None) -> None:
    out = out or sys.stdout
    out.write(f"{'state':<10} {'t_start_s':>9} {'duration_s':>10}\n")
    for i, (s, t) in enumerate(res.states):
        end = res.states[i + 1][1] if i + 1 < len(res.states) else res.t_end_s
        dur = "" if s == "Docked" else f"{end - t:10.1f}"
        out.write(f"{s:<10} {t:9.1f} {dur}\n")
    f = res.summary()["final_pose"]
    if res.docked:
        verdict = f"docked at {res.t_end_s:.1f} s"
    elif res.undocked:
        verdict = f"undocked at {res.t_end_s:.1f} s"
    else:
        verdict = f"NOT docked: {res.reason} ({res.detail}) after {res.t_end_s:.1f} s"
    if res.retries:
        verdict += f", {res.retries} retr{'y' if res.retries == 1 else 'ies'}"
    out.write(f"{verdict}; final pose x={f['x_cm']:.2f} cm y={f['y_cm']:.2f} cm heading={f['heading_deg']:.2f} deg\n")


def run(args) -> int:
    cfg = config.load(args.config)
    if args.light is not None:
        cfg.sim.real_light = args.light
    sc = scen.load(args.scenario)
    if args.start is not None:
        sc.start = tuple(args.start)
    from vdock.sim.runner import check_scenario, is_docked_pose
    check_scenario(cfg, sc, "--start" if args.start is not None else f"the start of scenario {args.scenario}")
    x, y, h = sc.start
    if is_docked_pose(cfg, x, y, h):
        raise InputError(f"refused: already docked at ({x:g}, {y:g}); run `vdock undock` first")
    if is_docked_pose(cfg, x, y):  # in the station, not facing the marker: no docking starts there
        raise InputError(f"refused: ({x:g}, {y:g}, {h:g} deg) is in the station but not docked (a heading within "
                         f"{cfg.sim.contact_heading_deg:g} deg of 90, sim.contact_heading_deg); start outside it")
    camera = args.camera or "rendered"
    if args.video and camera != "rendered":
        raise InputError("--video needs --camera rendered")
    if args.record and camera != "rendered":
        raise InputError("--record needs --camera rendered")
    inputs = (args.config, args.scenario)
    check_run_dir(args.out, "--out", args.force, SIM_FILES, inputs)
    if args.video is not None:  # (an empty name is refused there)
        from vdock.sim.rendered_source import check_video_name
        check_video_name(args.video, "--video")
        check_output(args.video, "--video", args.force, inputs)
    from vdock.telemetry import sinks_from_args

    if args.record:
        cfg.runtime.rate_hz = 1.0 / cfg.sim.dt_s
    if camera == "rendered":  # what the detector reads is the simulated camera's response (sim/real_light),
        from vdock.sim.real_light import detector_config  # and a recording's config says so for its replay

        cfg = detector_config(cfg, cfg.sim.real_light)
    sink = sinks_from_args(cfg, args, f"vdock sim {sc.name}")  # refuses an existing --record unless --force
    source = None
    with ExitStack() as stack:
        if sink is not None:
            stack.callback(sink.close)
        # the earlier run in --out stays until this one is done
        out = stack.enter_context(RunFolder(args.out, "--out", SIM_FILES))
        if camera == "rendered":
            from vdock.sim.rendered_source import RenderedSource

            video = stack.enter_context(atomic_path(args.video, "--video")) if args.video else None
            source = RenderedSource(cfg, video_path=video)
            stack.callback(source.close)
        partial = out.partial("log.csv")
        log = stack.enter_context(CsvLog(partial, LOG_FIELDS))  # flushed per cycle: a run that dies keeps it
        with noted(lambda: f"the log so far is in {partial}" if log.rows else "nothing was logged yet"):
            res = simulate(cfg, sc, source, camera, on_cycle=lambda row, _f: log.write(row), sink=sink)
        log.close()
        summary = res.summary()
        if source is not None:  # how the rendered frames were read: tracking, window searches, full frames
            p = source.pipeline
            summary["vision"] = {"tracked": p.tracked, "window": p.windowed, "full_frame": p.full}
        write_json(out.new / "summary.json", summary)
        plots = []
        if not args.no_plots:
            from vdock.plots import run_plots

            plots = run_plots(res.rows, cfg, out.new, sc.name)
        written = out.commit(["log.csv", "summary.json", *(p.name for p in plots)])
    print_timeline(res)
    if source is not None:
        v = summary["vision"]
        print(f"vision: {v['tracked']} frames tracked from the last, {v['window']} window searches, "
              f"{v['full_frame']} full-frame searches")
    if not args.no_plots:
        print("wrote " + ", ".join(str(p) for p in written))
    return res.exit_code

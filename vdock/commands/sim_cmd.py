"""``vdock sim``: one simulated docking; prints the state timeline, writes log, summary, plots."""

from __future__ import annotations

import sys

from vdock import config
from vdock.errors import InputError
from vdock.runlog import CsvLog, prepare_out_dir, write_json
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
    sc = scen.load(args.scenario)
    if args.start is not None:
        sc.start = tuple(args.start)
    from vdock.sim.runner import check_scenario, is_docked_pose
    check_scenario(cfg, sc, "--start" if args.start is not None else f"the start of scenario {args.scenario}")
    if is_docked_pose(cfg, sc.start[0], sc.start[1]):
        raise InputError(f"refused: already docked at ({sc.start[0]:g}, {sc.start[1]:g}); run `vdock undock` first")
    out = prepare_out_dir(args.out)
    camera = args.camera or "rendered"
    if args.video and camera != "rendered":
        raise InputError("--video needs --camera rendered")
    if args.record and camera != "rendered":
        raise InputError("--record needs --camera rendered")
    source = recorder = None
    if camera == "rendered":
        from vdock.sim.rendered_source import RenderedSource

        source = RenderedSource(cfg, video_path=args.video)
    if args.record:
        from vdock.recording import Recorder

        cfg.runtime.rate_hz = 1.0 / cfg.sim.dt_s
        recorder = Recorder(args.record, cfg)
    log = CsvLog(out / "log.csv", LOG_FIELDS)  # flushed per cycle: a run that dies keeps its log
    try:
        res = simulate(cfg, sc, source, camera, recorder=recorder, on_cycle=lambda row, _f: log.write(row))
    finally:
        log.close()
        if source is not None:
            source.close()
        if recorder is not None:
            recorder.close()
    summary = res.summary()
    if source is not None:  # how the rendered frames were read: tracking, window searches, full frames
        p = source.pipeline
        summary["vision"] = {"tracked": p.tracked, "window": p.windowed, "full_frame": p.full}
    write_json(out / "summary.json", summary)
    print_timeline(res)
    if source is not None:
        v = summary["vision"]
        print(f"vision: {v['tracked']} frames tracked from the last, {v['window']} window searches, "
              f"{v['full_frame']} full-frame searches")
    if not args.no_plots:
        from vdock.plots import run_plots

        paths = run_plots(res.rows, cfg, out, sc.name)
        print("wrote " + ", ".join(str(p) for p in [out / "log.csv", out / "summary.json", *paths]))
    return res.exit_code

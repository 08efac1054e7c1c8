"""``vdock video IN``: detector, tracker and the open-loop state machine over a video file."""

from __future__ import annotations

import statistics
import sys
import time
from contextlib import ExitStack
from pathlib import Path

import cv2

from vdock import config
from vdock.argtypes import path
from vdock.control.decision import DecisionMaker
from vdock.errors import InputError
from vdock.fileio import add_force, atomic_path, check_output, check_outputs_differ
from vdock.runlog import CsvLog

VIDEO_FIELDS = ("frame", "t_s", "B_f", "L_found", "R_found", "u_L", "u_B", "u_R", "dl", "state", "v_cmd_cm_s",
                "w_cmd_rad_s", "servo_cmd_deg")


def add_parser(sub, add_config, triple) -> None:
    p = sub.add_parser("video", help="run detection, tracking and the open-loop state machine over a video")
    p.add_argument("input", type=path, metavar="IN")
    p.add_argument("--out", type=path, metavar="F", help="annotated video (.mp4 or .avi)")
    p.add_argument("--csv", type=path, metavar="F", help="per-frame features, found flags, state and commands")
    from vdock.telemetry import add_arguments

    add_arguments(p, pace=True)
    add_force(p)
    add_config(p)


def open_video(path: Path) -> cv2.VideoCapture:
    if not path.exists():
        raise InputError(f"{path}: no such file")
    if path.is_dir():
        raise InputError(f"{path}: is a folder, not a video")
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise InputError(f"{path}: not a readable video")
    return cap


def run(args) -> int:
    cfg = config.load(args.config)
    path = Path(args.input)
    inputs = (path, args.config)
    for flag, out in (("--out", args.out), ("--csv", args.csv)):
        if out:
            check_output(out, flag, args.force, inputs)
    if args.out:
        from vdock.sim.rendered_source import check_video_name
        check_video_name(args.out, "--out")
    check_outputs_differ({"--out": args.out, "--csv": args.csv, "--record": args.record})
    if args.record:
        from vdock.telemetry.mcap_file import recording_path
        recording_path(args.record, args.force, inputs)
    with ExitStack() as stack:
        video_tmp = stack.enter_context(atomic_path(args.out, "--out")) if args.out else None
        csv_tmp = stack.enter_context(atomic_path(args.csv, "--csv")) if args.csv else None
        return _run(args, cfg, path, video_tmp, csv_tmp)


def _run(args, cfg, path: Path, video_tmp, csv_tmp) -> int:
    # (here, not at the top: the parser imports every command, and these take a second)
    from vdock.vision.annotate import annotate
    from vdock.vision.pipeline import VisionPipeline
    from vdock.vision.tracker import camera_rate

    cap = open_video(path)
    total = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
    fps = cap.get(cv2.CAP_PROP_FPS) or cfg.camera.fps
    dt = 1.0 / fps
    pipe, dm = VisionPipeline(cfg), DecisionMaker(cfg)
    writer = log = None
    from vdock.telemetry import Cycle, sinks_from_args

    sink = sinks_from_args(cfg, args, f"vdock video {path.name}", control="algorithm1")
    if csv_tmp:
        log = CsvLog(csv_tmp, VIDEO_FIELDS)
    from tqdm import tqdm

    bar = tqdm(total=total or None, desc=path.name, unit="frame", file=sys.stderr, disable=None, leave=False)
    k = decoded = failed = found = 0
    dls, times = [], []
    servo = prev_servo = 0.0
    w_cmd = 0.0
    misses = 0
    try:
        while True:
            ok, img = cap.read()
            if not ok or img is None:
                if total and decoded + failed < total and misses < 5:
                    failed += 1  # a frame that does not decode: count it, skip it
                    misses += 1
                    k += 1
                    bar.update(1)
                    continue
                break
            misses = 0
            mismatch = cfg.camera.size_mismatch(img.shape[1], img.shape[0]) if decoded == 0 else ""
            if mismatch:  # said once, on the first frame
                sys.stderr.write(f"vdock video: warning: {path}: {mismatch}\n")
            if writer is None and video_tmp:
                from vdock.sim.rendered_source import VideoOut
                writer = VideoOut(video_tmp, (img.shape[1], img.shape[0]), fps)
            t0 = time.perf_counter()
            rate = camera_rate(w_cmd, servo, prev_servo, dt)
            feats, det = pipe.process(img, dt, rate)
            cmd = dm.step(feats, servo, dt)
            times.append(1e3 * (time.perf_counter() - t0))
            if sink is not None:
                sink.cycle(Cycle(k, k * dt, dt, dm.state.label, cmd.v_cm_s, cmd.w_rad_s, cmd.servo_deg, frame=img,
                                 detection=det, features=feats, conditions=dm.conditions, servo_deg=servo,
                                 cam_rate_rad_s=rate, latency_ms=times[-1]))
            prev_servo, servo, w_cmd = servo, cmd.servo_deg, cmd.w_rad_s  # open loop: the servo follows
            decoded += 1
            if feats.B_f:
                found += 1
                dls.append(feats.dl)
            r = lambda x: None if x is None else round(float(x), 3)  # noqa: E731
            row = {"frame": k, "t_s": round(k * dt, 4), "B_f": int(feats.B_f), "L_found": int(feats.u_L is not None),
                   "R_found": int(feats.u_R is not None), "u_L": r(feats.u_L), "u_B": r(feats.u_B),
                   "u_R": r(feats.u_R), "dl": r(feats.dl), "state": dm.state.label, "v_cmd_cm_s": cmd.v_cm_s,
                   "w_cmd_rad_s": cmd.w_rad_s, "servo_cmd_deg": cmd.servo_deg}
            if log:
                log.write(row)
            if writer:
                writer.write(annotate(img, det, feats, (f"frame {k}  {dm.state.label}",
                                                         f"v={cmd.v_cm_s:.1f} cm/s w={cmd.w_rad_s:.3f} rad/s "
                                                         f"servo={cmd.servo_deg:.0f} deg")))
            k += 1
            bar.update(1)
    finally:
        bar.close()
        cap.release()
        with ExitStack() as closing:  # each one closed, also when another fails (a full disk)
            if sink is not None:
                closing.callback(sink.close)
            if log:
                closing.callback(log.close)
            if writer:
                closing.callback(writer.close)
    if decoded == 0:
        raise InputError(f"{path}: no frame could be decoded")
    rate_txt = f"{100.0 * found / decoded:.1f} %"
    dl_txt = f"{min(dls):.1f}-{max(dls):.1f} px" if dls else "-"
    print(f"{path}: {decoded} frames ({failed} failed to decode), B found in {rate_txt}, dl {dl_txt}, "
          f"{statistics.median(times):.2f} ms per frame (median)")
    if total and decoded + failed < total:
        sys.stderr.write(f"vdock video: {path}: truncated: {decoded + failed} of {total} frames\n")
        return 2
    return 0

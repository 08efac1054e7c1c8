"""``vdock calibrate intrinsics|lset|colours``: camera intrinsics, l_set, the detector's colour classes."""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np

from vdock import config
from vdock.argtypes import number, path
from vdock.config import COORD_LIMIT_CM
from vdock.errors import InputError
from vdock.fileio import add_force, check_output

MAX_PATTERN = 100  # corners or circles across or down: more is a typo
MAX_MARGIN = 15.0  # hue units each side: four classes share 180, wider ones overlap their neighbours


def add_parser(sub, add_config, triple) -> None:
    p = sub.add_parser("calibrate", help="camera intrinsics, l_set, colour classes")
    cs = p.add_subparsers(dest="cal_command", metavar="SUBCOMMAND")
    cs.required = True
    a = cs.add_parser("intrinsics", help="OpenCV calibration from board views; writes ROS camera_info YAML")
    _sources(a)
    a.add_argument("--board", choices=["chessboard", "charuco", "circles", "acircles"], default="chessboard",
                   help="chessboard, ChArUco, OpenCV's symmetric or asymmetric circle grid (default chessboard)")
    a.add_argument("--size", metavar="CxR", help="the board as OpenCV and ROS camera_calibration give it: inner "
                                                "corners across x down (9x6 on a 10x7-square board), or circles "
                                                "per row x rows of a circle grid (4x11)")
    a.add_argument("--rows", type=int, default=None, help="squares down (default 7); or use --size")
    a.add_argument("--cols", type=int, default=None, help="squares across (default 10); or use --size")
    a.add_argument("--square-mm", type=float, default=25.0,
                   help="side of a square in mm; for circle grids the circle spacing (acircles: OpenCV's, half "
                        "the distance between two circles of a row) (default 25)")
    a.add_argument("--max-rms-px", type=float, default=1.5,
                   help="refuse a calibration whose RMS reprojection error is above this (default 1.5 px)")
    a.add_argument("--out", type=path, required=True, metavar="F.yaml")
    add_force(a)
    add_config(a)
    b = cs.add_parser("lset", help="l_set from dl samples with the robot D in front of the entrance")
    b.add_argument("--distance-cm", type=number(gt=0, hi=COORD_LIMIT_CM), required=True, metavar="D",
                   help=f"the robot's distance from the marker (cm, up to {COORD_LIMIT_CM:g})")
    _sources(b)
    b.add_argument("--write", type=path, metavar="CONFIG", help="set decision.l_set_px in this config file")
    add_config(b)
    c = cs.add_parser("colours", help="the detector's hue ranges (and saturation floors) from views of the "
                                      "marker in this light; finds the marker by its bands when the classes do not")
    _sources(c)
    c.add_argument("--margin", type=float, default=8.0,
                   help="OpenCV hue units (0-180 a full turn) added each side of the seen span, 0-15 (default 8)")
    c.add_argument("--region", type=_region, metavar="X0,Y0,X1,Y1",
                   help="where the marker is in the views (pixels), for finding it by its bands")
    c.add_argument("--hues-only", action="store_true",
                   help="leave detector.norm_sat_min and white_cast_sat_max as they are")
    c.add_argument("--write", type=path, metavar="CONFIG", help="set the detector's colour keys in this config file")
    add_config(c)


def _region(text: str) -> tuple[int, int, int, int]:
    import argparse
    try:
        x0, y0, x1, y1 = (int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X0,Y0,X1,Y1 in pixels, got {text!r}") from None
    if not (0 <= x0 < x1 <= 100000 and 0 <= y0 < y1 <= 100000):
        raise argparse.ArgumentTypeError(f"region {text!r}: need 0 <= X0 < X1 and 0 <= Y0 < Y1")
    return x0, y0, x1, y1


def _sources(p) -> None:
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--images", type=path, metavar="DIR")
    g.add_argument("--video", type=path, metavar="F")
    g.add_argument("--camera", metavar="N", help="a camera device index")
    p.add_argument("--frames", type=int, default=60, help="frames to take from a video or camera (default 60)")


def frames(args, cfg) -> Iterator[tuple[str, np.ndarray]]:
    if args.images:
        from vdock.commands.detect_cmd import expand, read_image
        d = Path(args.images)
        if not d.is_dir():
            raise InputError(f"--images {d}: not a folder")
        files = expand([str(d)])
        if not files:
            raise InputError(f"--images {d}: no images in it")
        for f in files:
            try:
                img = read_image(f)
            except InputError as exc:
                sys.stderr.write(f"vdock calibrate: {exc}, skipped\n")
                continue
            yield f.name, img
        return
    if args.video:
        from vdock.commands.video_cmd import open_video
        cap = open_video(Path(args.video))
        total = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        step = max(1, total // args.frames) if total else 1
        k = n = 0
        while n < args.frames:
            ok, img = cap.read()
            if not ok:
                break
            if k % step == 0:
                yield f"frame{k:05d}", img
                n += 1
            k += 1
        cap.release()
        if n == 0:
            raise InputError(f"--video {args.video}: no frame could be decoded")
        return
    from vdock.drivers.camera.opencv_camera import OpenCVCamera
    from vdock.drivers.interfaces import DeviceError
    try:
        cam = OpenCVCamera(cfg.camera, str(args.camera))
    except DeviceError as exc:
        raise InputError(str(exc)) from None
    try:
        last = -1
        n = 0
        t_end = time.monotonic() + 60
        while n < args.frames and time.monotonic() < t_end:
            f = cam.latest()
            if cam.ended and (f is None or f.seq == last):
                if cam.error:
                    raise InputError(f"{cam.name}: {cam.error}")
                break
            if f is not None and f.seq != last:
                last = f.seq
                yield f"cam{f.seq:05d}", f.image
                n += 1
                time.sleep(0.3)  # move the board between views
            time.sleep(0.01)
    finally:
        cam.close()


def source_files(args) -> list:
    """The files the views come from (never an output)."""
    if args.images:
        from vdock.commands.detect_cmd import expand
        return expand([args.images]) if Path(args.images).is_dir() else []
    return [args.video] if args.video else []


def run(args) -> int:
    cfg = config.load(args.config)
    if args.frames < 1:
        raise InputError(f"--frames must be at least 1, got {args.frames}")
    if args.cal_command == "intrinsics":
        return _intrinsics(args, cfg)
    if args.cal_command == "colours":
        return _colours(args, cfg)
    return _lset(args, cfg)


def board_of(args):
    """The board from --size (OpenCV's pattern) or --rows/--cols (squares), refused in one line
    when it cannot be a board."""
    from vdock.calibration.intrinsics import CIRCLE_GRIDS, Board

    if not (math.isfinite(args.square_mm) and 0 < args.square_mm <= 10000):
        raise InputError(f"--square-mm must be a positive length in mm, got {args.square_mm}")
    if not (math.isfinite(args.max_rms_px) and args.max_rms_px > 0):
        raise InputError(f"--max-rms-px must be positive, got {args.max_rms_px}")
    grid = args.board in CIRCLE_GRIDS
    if args.size is not None:
        if args.rows is not None or args.cols is not None:
            raise InputError("give the board either as --size (inner corners) or as --rows/--cols (squares)")
        try:
            c, r = (int(x) for x in args.size.lower().split("x"))
        except ValueError:
            raise InputError(f"--size: expected COLSxROWS such as 9x6, got {args.size!r}") from None
        board = Board.from_pattern(args.board, c, r, args.square_mm)
    elif grid:
        raise InputError(f"--board {args.board}: give the grid as --size CIRCLES_PER_ROWxROWS (such as 4x11)")
    else:
        board = Board(args.board, 7 if args.rows is None else args.rows, 10 if args.cols is None else args.cols,
                      args.square_mm)
    c, r = board.inner
    if not (3 <= c and 3 <= r):
        need = "3 circles each way" if grid else "4 squares (3 inner corners) each way"
        raise InputError(f"the board needs at least {need}, got {board.describe()}")
    if not (c <= MAX_PATTERN and r <= MAX_PATTERN):
        most = f"{MAX_PATTERN} circles" if grid else f"{MAX_PATTERN + 1} squares ({MAX_PATTERN} inner corners)"
        raise InputError(f"the board has at most {most} each way, got {board.describe()}")
    return board


def _intrinsics(args, cfg) -> int:
    from vdock.calibration.camera_info import write_camera_info
    from vdock.calibration.intrinsics import calibrate

    board = board_of(args)
    check_output(args.out, "--out", args.force, [args.config, *source_files(args)])
    print(f"board: {board.describe()}")
    cal = calibrate(frames(args, cfg), board)
    for v in cal.views:
        tail = (f"error {v.error_px:.3f} px" if v.error_px is not None else "kept") if v.used else f"rejected: {v.why}"
        print(f"  {v.name:16s} {tail}")
    size_hint = ("check --size (circles per row x rows)" if board.kind in ("circles", "acircles") else
                 "check the board size: --rows/--cols count squares, --size inner corners (OpenCV's 9x6 board "
                 "is --rows 7 --cols 10 or --size 9x6)")
    if cal.info is None:
        raise InputError(f"only {cal.used} usable views of the {board.describe()} (need 5): {size_hint}")
    K = cal.info.K
    aspect = K[0, 0] / K[1, 1] if K[1, 1] > 0 else math.inf
    if not (cal.rms_px <= args.max_rms_px and 0.5 <= aspect <= 2.0):
        raise InputError(f"refused: RMS {cal.rms_px:.2f} px (bound {args.max_rms_px:g}, --max-rms-px), "
                         f"fx {K[0, 0]:.0f} fy {K[1, 1]:.0f}: most likely a wrong board size ({size_hint}); else blurred views "
                         f"or a board that is not flat; {args.out} not written")
    write_camera_info(cal.info, args.out)
    print(f"{cal.used} views used of {len(cal.views)}; RMS {cal.rms_px:.3f} px; coverage {100 * cal.coverage:.0f} % "
          f"of the image; fx {K[0, 0]:.2f} fy {K[1, 1]:.2f} cx {K[0, 2]:.2f} cy {K[1, 2]:.2f}; "
          f"dist {np.round(cal.info.dist, 4).tolist()}; wrote {args.out}")
    if cal.coverage < 0.5:
        print("warning: the corners covered less than half of the image: add views near the edges and corners")
    return 0


def _lset(args, cfg) -> int:
    from vdock.calibration.lset import estimate, write_lset
    from vdock.vision.detector import MarkerDetector

    if args.write:
        from vdock.calibration.config_edit import check_editable
        check_editable(args.write, ["decision.l_set_px"], source_files(args))
    det = MarkerDetector(cfg)
    samples = []
    n = 0
    for _, img in frames(args, cfg):
        n += 1
        f = det.detect(img).features
        if f.B_f:
            samples.append(f.dl)
    est = estimate(samples, cfg.camera.ky_px, cfg.benchmark.border_cm, args.distance_cm)
    lo, hi = est.ci95_px
    print(f"l_set = {est.l_set_px:.2f} px (spread {est.spread_px:.2f} px, 95 % interval {lo:.2f}-{hi:.2f} px) "
          f"from {est.samples} of {n} frames ({est.rejected} outliers dropped)")
    print(f"k_y l_B / D = {cfg.camera.ky_px:.1f} x {cfg.benchmark.border_cm:g} / {args.distance_cm:g} = "
          f"{est.expected_px:.2f} px: {100 * est.deviation:+.2f} %")
    if est.warn:
        print(f"warning: l_set differs from the intrinsics' prediction by {100 * est.deviation:+.1f} % (> 3 %): "
              f"check the distance, the intrinsics or the marker's l_B")
    if args.write:
        write_lset(args.write, est.l_set_px)
        print(f"wrote decision.l_set_px = {est.l_set_px:.2f} to {args.write}")
    return 0


def _colours(args, cfg) -> int:
    import copy

    from vdock.calibration.colours import CLASSES, collect, config_values, fit_classes, floors
    from vdock.calibration.config_edit import nested, set_keys
    from vdock.vision.detector import MarkerDetector

    if not (math.isfinite(args.margin) and 0 <= args.margin <= MAX_MARGIN):
        raise InputError(f"--margin must be 0-{MAX_MARGIN:g} (OpenCV hue units, 0-180 around the circle), "
                         f"got {args.margin}")
    if args.write:
        from vdock.calibration.config_edit import check_editable
        keys = [f"detector.{c}.{k}" for c in CLASSES for k in ("hue_lo", "hue_hi")]
        keys += [] if args.hues_only else [f"detector.{k}" for k in ("norm_sat_min", "white_cast_sat_max")]
        check_editable(args.write, keys, source_files(args))
    views = list(frames(args, cfg))
    s = collect(views, MarkerDetector(cfg), cfg, args.region)
    if s.views == 0 and s.found_by_bands == 0:
        raise InputError(f"the marker was found in none of the {s.seen} views, neither with the current colour "
                         f"classes nor by its black and white bands: show it face-on (L and R in view), or give "
                         f"--region X0,Y0,X1,Y1 around it")
    fits = fit_classes(s, args.margin)
    levels = None if args.hues_only else floors(fits, s)
    print(f"marker found in {s.views} of {s.seen} views with the current classes"
          + (f", in {s.found_by_bands} more by its bands" if s.found_by_bands else ""))
    print("  colour   pixels  hue median  range now     was          S p2")
    for c in CLASSES:
        f, old = fits[c], getattr(cfg.detector, c)
        print(f"  {c:7s} {f.samples:7d}  {f.hue_median:9.1f}   {f.hue_lo:5.1f}-{f.hue_hi:5.1f}   "
              f"{old.hue_lo:5.1f}-{old.hue_hi:5.1f}  {f.sat_p2:5.2f}")
    if levels is not None:
        print("  " + ", ".join(f"{k} {getattr(cfg.detector, k):g} -> {v:g}" for k, v in levels.items()))
    new = config.from_dict(nested(config_values(fits, levels)), base=copy.deepcopy(cfg))
    before = sum(MarkerDetector(cfg).detect(img).features.B_f for _, img in views)
    again = sum(MarkerDetector(new).detect(img).features.B_f for _, img in views)
    print(f"with the new classes the marker is found in {again} of {s.seen} views (now {before})")
    if again < before or again == 0:
        raise InputError(f"not written: the new classes find the marker in {again} of {s.seen} views, the current "
                         f"ones in {before}" + (f"; {args.write} is unchanged" if args.write else ""))
    if args.write:
        set_keys(args.write, config_values(fits, levels))
        print(f"wrote the detector's colour classes to {args.write}")
    return 0

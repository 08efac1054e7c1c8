"""``vdock detect PATH...``: run the marker detector on images, one JSON line each."""

from __future__ import annotations

import sys
from pathlib import Path

import cv2

from vdock import config
from vdock.errors import InputError
from vdock.runlog import json_text
from vdock.vision.annotate import annotate
from vdock.vision.detector import MarkerDetector

IMAGE_EXT = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm"}


def add_parser(sub, add_config, triple) -> None:
    p = sub.add_parser("detect", help="detect the marker in images (one JSON object per line)")
    p.add_argument("paths", nargs="+", metavar="PATH", help="image files or folders of images")
    p.add_argument("--annotate", metavar="DIR", help="write each image with the detection drawn")
    add_config(p)


def expand(paths: list[str]) -> list[Path]:
    out: list[Path] = []
    for s in paths:
        p = Path(s)
        if p.is_dir():
            out.extend(sorted(q for q in p.iterdir() if q.suffix.lower() in IMAGE_EXT and q.is_file()))
        else:
            out.append(p)
    return out


def run(args) -> int:
    cfg = config.load(args.config)
    det = MarkerDetector(cfg)
    ann = Path(args.annotate) if args.annotate else None
    if ann is not None:
        try:
            ann.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"--annotate {ann}: {exc.strerror}") from None
    files = expand(args.paths)
    if not files:
        raise InputError("no images found in " + ", ".join(args.paths))
    bad = 0
    for p in files:
        if not p.exists():
            sys.stderr.write(f"vdock detect: {p}: no such file\n")
            bad += 1
            continue
        img = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if img is None:
            sys.stderr.write(f"vdock detect: {p}: not a readable image\n")
            bad += 1
            continue
        d = det.detect(img)
        rec = {"image": str(p), **d.features.as_dict()}
        sys.stdout.write(json_text(rec) + "\n")
        sys.stdout.flush()
        if ann is not None:
            cv2.imwrite(str(ann / (p.stem + "_det.png")), annotate(img, d))
    return 2 if bad else 0

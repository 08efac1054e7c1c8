"""``vdock detect PATH...``: run the marker detector on images, one JSON line each."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import cv2
import numpy as np

from vdock import config
from vdock.errors import InputError
from vdock.vision.annotate import annotate
from vdock.vision.detector import MarkerDetector

IMAGE_EXT = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm"}


def add_parser(sub, add_config, triple) -> None:
    p = sub.add_parser("detect", help="detect the marker in images (one JSON object per line)")
    p.add_argument("paths", nargs="+", metavar="PATH", help="image files or folders of images")
    p.add_argument("--annotate", metavar="DIR", help="write each image with the detection drawn")
    p.add_argument("--explain", action="store_true",
                   help="name the stage that rejected each candidate (JSON key \"explain\", and on the annotation)")
    p.add_argument("--masks", metavar="DIR", help="write each image's coarse colour classes (with the banding) as PNG")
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


_CLASS_BGR = np.array([[0, 0, 0], [0, 0, 255], [0, 255, 255], [0, 200, 0], [255, 0, 0]], np.uint8)


def class_image(small: np.ndarray, lab: np.ndarray) -> np.ndarray:
    """The coarse image beside its pixels that have the marker's banding, painted in their class."""
    return np.hstack([small, _CLASS_BGR[lab]])


def run(args) -> int:
    cfg = config.load(args.config)
    det = MarkerDetector(cfg)
    ann = Path(args.annotate) if args.annotate else None
    if ann is not None:
        try:
            ann.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"--annotate {ann}: {exc.strerror}") from None
    masks = Path(args.masks) if args.masks else None
    if masks is not None:
        try:
            masks.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"--masks {masks}: {exc.strerror}") from None
    explain = args.explain or masks is not None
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
        d = det.detect(img, explain=explain)
        rec = {"image": str(p), **d.features.as_dict()}
        if args.explain:
            rec["explain"] = d.explain
        sys.stdout.write(json.dumps(rec) + "\n")
        sys.stdout.flush()
        if ann is not None:
            lines = tuple(d.explain) if args.explain else ()
            cv2.imwrite(str(ann / (p.stem + "_det.png")), annotate(img, d, None, lines))
        if masks is not None:
            cv2.imwrite(str(masks / (p.stem + "_classes.png")), class_image(*det.last_masks))
    return 2 if bad else 0

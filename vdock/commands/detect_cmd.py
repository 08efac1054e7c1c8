"""``vdock detect PATH...``: run the marker detector on images, one JSON line each."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import cv2
import numpy as np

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


def read_image(path: Path) -> Optional[np.ndarray]:
    """The image at ``path`` in BGR, or None when it is not a whole image. A JPEG or PNG cut
    short still decodes (grey or garbage at the bottom), so its end marker is checked first."""
    try:
        data = path.read_bytes()
    except OSError:
        return None
    tail = data.rstrip(b"\0\r\n ")
    if data[:2] == b"\xff\xd8" and not tail.endswith(b"\xff\xd9"):
        return None  # JPEG without its end-of-image marker
    if data[:8] == b"\x89PNG\r\n\x1a\n" and b"IEND" not in data[-16:]:
        return None  # PNG without its end chunk
    return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR) if data else None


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
    warned = False  # about a frame size that differs from the config: once
    for p in files:
        if not p.exists():
            sys.stderr.write(f"vdock detect: {p}: no such file\n")
            bad += 1
            continue
        img = read_image(p)
        if img is None:
            sys.stderr.write(f"vdock detect: {p}: not a readable image (or cut short)\n")
            bad += 1
            continue
        mismatch = cfg.camera.size_mismatch(img.shape[1], img.shape[0])
        if mismatch and not warned:
            sys.stderr.write(f"vdock detect: warning: {p}: {mismatch}\n")
            warned = True
        d = det.detect(img)
        rec = {"image": str(p), **d.features.as_dict()}
        sys.stdout.write(json_text(rec) + "\n")
        sys.stdout.flush()
        if ann is not None:
            cv2.imwrite(str(ann / (p.stem + "_det.png")), annotate(img, d))
    return 2 if bad else 0

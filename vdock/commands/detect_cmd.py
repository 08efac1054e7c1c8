"""``vdock detect PATH...``: run the marker detector on images, one JSON line each."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import cv2

from vdock import config
from vdock.errors import InputError
from vdock.fileio import add_force, atomic_path, check_output, check_writable_dir

IMAGE_EXT = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm"}


def add_parser(sub, add_config, triple) -> None:
    p = sub.add_parser("detect", help="detect the marker in images (one JSON object per line)")
    p.add_argument("paths", nargs="+", metavar="PATH", help="image files or folders of images")
    p.add_argument("--annotate", metavar="DIR", help="write each image with the detection drawn "
                                                     "(NAME_det.png; inputs that share a name get their folder "
                                                     "and extension in it)")
    add_force(p)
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


def annotation_names(files: list[Path]) -> list[str]:
    """One distinct annotation file name per input: ``a_det.png``, or, for inputs that share a
    stem (``a.png``, ``a.jpg``, ``sub/a.png``), the path relative to their common folder with
    the extension (``a_png_det.png``, ``a_jpg_det.png``, ``sub_a_png_det.png``)."""
    stems: dict[str, int] = {}
    for p in files:
        stems[p.stem] = stems.get(p.stem, 0) + 1
    absolute = [p.absolute() for p in files]
    common = Path(os.path.commonpath([str(p.parent) for p in absolute])) if files else Path()
    names, used = [], set()
    for p, a in zip(files, absolute):
        base = p.stem if stems[p.stem] == 1 else str(a.relative_to(common)).replace(os.sep, "_").replace(".", "_")
        name, k = f"{base}_det.png", 2
        while name in used:  # a name made of another's folder and stem
            name, k = f"{base}_{k}_det.png", k + 1
        used.add(name)
        names.append(name)
    return names


def run(args) -> int:
    from vdock.vision.annotate import annotate
    from vdock.vision.detector import MarkerDetector

    cfg = config.load(args.config)
    det = MarkerDetector(cfg)
    files = expand(args.paths)
    if not files:
        raise InputError("no images found in " + ", ".join(args.paths))
    ann = Path(args.annotate) if args.annotate else None
    outputs: list[Path] = []
    if ann is not None:
        if ann.exists() and not ann.is_dir():
            raise InputError(f"--annotate {ann}: exists and is not a folder")
        check_writable_dir(ann, "--annotate", ann)
        outputs = [ann / n for n in annotation_names(files)]
        for o in outputs:  # all refused before any is written
            check_output(o, "--annotate", args.force, files)
    bad = 0
    for i, p in enumerate(files):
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
        if ann is not None:
            with atomic_path(outputs[i], "--annotate") as tmp:
                if not cv2.imwrite(str(tmp), annotate(img, d)):
                    raise InputError(f"--annotate {outputs[i]}: cannot write")
            rec["annotated"] = str(outputs[i])
        sys.stdout.write(json.dumps(rec) + "\n")
        sys.stdout.flush()
    return 2 if bad else 0

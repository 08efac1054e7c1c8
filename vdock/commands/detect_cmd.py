"""``vdock detect PATH...``: run the marker detector on images, one JSON line each."""

from __future__ import annotations

import os
import stat
import sys
from pathlib import Path

import cv2
import numpy as np

from vdock import config
from vdock.argtypes import path
from vdock.config import MAX_SIZE_PX
from vdock.errors import InputError
from vdock.fileio import add_force, atomic_path, check_output, check_writable_dir
from vdock.runlog import json_text

IMAGE_EXT = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm"}


def add_parser(sub, add_config, triple) -> None:
    p = sub.add_parser("detect", help="detect the marker in images (one JSON object per line)")
    p.add_argument("paths", nargs="+", type=path, metavar="PATH", help="image files or folders of images")
    p.add_argument("--annotate", type=path, metavar="DIR",
                   help="write each image with the detection drawn (NAME_det.png; inputs that share a name get "
                        "their folder and extension in it)")
    p.add_argument("--explain", action="store_true",
                   help="name the stage that rejected each candidate (JSON key \"explain\", and on the annotation)")
    p.add_argument("--masks", type=path, metavar="DIR",
                   help="write each image's coarse colour classes (with the banding) as NAME_classes.png")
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


_CLASS_BGR = np.array([[0, 0, 0], [0, 0, 255], [0, 255, 255], [0, 200, 0], [255, 0, 0]], np.uint8)


def class_image(small: np.ndarray, lab: np.ndarray) -> np.ndarray:
    """The coarse image beside its pixels that have the marker's banding, painted in their class."""
    return np.hstack([small, _CLASS_BGR[lab]])


def _output_folder(folder: Path, flag: str, files: list[Path], suffix: str, force: bool) -> list[Path]:
    """One output per input in ``folder`` (distinct names), all checked before any is written."""
    if folder.exists() and not folder.is_dir():
        raise InputError(f"{flag} {folder}: exists and is not a folder")
    check_writable_dir(folder, flag, folder)
    outputs = [folder / n.replace("_det.png", suffix) for n in annotation_names(files)]
    for o in outputs:
        check_output(o, flag, force, files)
    return outputs


def _write_image(path: Path, flag: str, img: np.ndarray) -> None:
    with atomic_path(path, flag) as tmp:
        if not cv2.imwrite(str(tmp), img):
            raise InputError(f"{flag} {path}: cannot write")
# the largest frame (config.MAX_SIZE_PX) uncompressed at 16 bits RGBA, 128 MB: a bigger file is no image of vdock's
MAX_IMAGE_BYTES = MAX_SIZE_PX[0] * MAX_SIZE_PX[1] * 4 * 2


def _image_bytes(path: Path) -> bytes:
    """The bytes of the image file ``path``, refused before any is read when it is neither a
    regular file nor a pipe (a folder, a device such as /dev/zero) or larger than
    :data:`MAX_IMAGE_BYTES` (a pipe: when more than that comes through it)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)  # (a FIFO with no writer would block the open)
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror or exc})") from None
    with os.fdopen(fd, "rb") as fh:
        st = os.fstat(fd)
        if not (stat.S_ISREG(st.st_mode) or stat.S_ISFIFO(st.st_mode)):  # (a pipe: /dev/stdin, <(cmd))
            raise InputError(f"{path}: not a regular file or a pipe")
        if stat.S_ISFIFO(st.st_mode):
            os.set_blocking(fd, True)
        if st.st_size > MAX_IMAGE_BYTES:
            raise InputError(f"{path}: {st.st_size / 2**20:.0f} MB, larger than an image can be "
                             f"({MAX_IMAGE_BYTES >> 20} MB)")
        try:
            data = fh.read(MAX_IMAGE_BYTES + 1)  # (a file that grows meanwhile is cut here)
        except OSError as exc:
            raise InputError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if len(data) > MAX_IMAGE_BYTES:
        raise InputError(f"{path}: larger than an image can be ({MAX_IMAGE_BYTES >> 20} MB)")
    return data


def read_image(path: Path) -> np.ndarray:
    """The image at ``path`` in BGR; :class:`InputError` naming it when it is no file, too big,
    or not a whole image. A JPEG or PNG cut short still decodes (grey or garbage at the bottom),
    so its end marker is checked first."""
    data = _image_bytes(path)
    tail = data.rstrip(b"\0\r\n ")
    whole = not (data[:2] == b"\xff\xd8" and not tail.endswith(b"\xff\xd9")  # JPEG without its end marker
                 or data[:8] == b"\x89PNG\r\n\x1a\n" and b"IEND" not in data[-16:])  # PNG without its end chunk
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR) if data and whole else None
    if img is None:
        raise InputError(f"{path}: not a readable image (or cut short)")
    return img


def run(args) -> int:
    from vdock.vision.annotate import annotate
    from vdock.vision.detector import MarkerDetector

    cfg = config.load(args.config)
    det = MarkerDetector(cfg)
    files = expand(args.paths)
    if not files:
        raise InputError("no images found in " + ", ".join(args.paths))
    ann = Path(args.annotate) if args.annotate else None
    outputs = _output_folder(ann, "--annotate", files, "_det.png", args.force) if ann is not None else []
    masks = _output_folder(Path(args.masks), "--masks", files, "_classes.png", args.force) if args.masks else []
    explain = args.explain or bool(masks)
    bad = 0
    warned = False  # about a frame size that differs from the config: once
    for i, p in enumerate(files):
        try:
            img = read_image(p)
        except InputError as exc:
            sys.stderr.write(f"vdock detect: {exc}\n")
            bad += 1
            continue
        mismatch = cfg.camera.size_mismatch(img.shape[1], img.shape[0])
        if mismatch and not warned:
            sys.stderr.write(f"vdock detect: warning: {p}: {mismatch}\n")
            warned = True
        d = det.detect(img, explain=explain)
        rec = {"image": str(p), **d.features.as_dict()}
        if args.explain:
            rec["explain"] = d.explain
        if ann is not None:
            _write_image(outputs[i], "--annotate", annotate(img, d, None, tuple(d.explain) if args.explain else ()))
            rec["annotated"] = str(outputs[i])
        if masks:
            _write_image(masks[i], "--masks", class_image(*det.last_masks))
        sys.stdout.write(json_text(rec) + "\n")
        sys.stdout.flush()
    return 2 if bad else 0

"""``vdock marker --out F.pdf|F.svg``: the marker to print at 1:1 and fold at the spine."""

from __future__ import annotations

from pathlib import Path

from vdock import config
from vdock.argtypes import path
from vdock.errors import InputError
from vdock.fileio import add_force, atomic_path, check_output


def add_parser(sub, add_config, triple) -> None:
    p = sub.add_parser("marker", help="print the V marker 1:1 (PDF or SVG) with a fold/mount guide")
    p.add_argument("--out", type=path, required=True, metavar="F", help="output file, .pdf or .svg")
    add_force(p)
    add_config(p)


def run(args) -> int:
    cfg = config.load(args.config)
    out = Path(args.out)
    if out.suffix.lower() not in (".pdf", ".svg"):
        raise InputError(f"--out {out}: use a .pdf or .svg file name")
    check_output(out, "--out", args.force, (args.config,))
    from vdock.marker_print import draw_marker_sheet

    with atomic_path(out, "--out") as tmp:
        draw_marker_sheet(cfg, tmp)
    print(f"wrote {out} (print at 100% scale; check the 10 cm scale bar)")
    return 0

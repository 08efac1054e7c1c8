"""``vdock replay FILE.mcap``: re-run vision and control on a recording; report differences."""

from __future__ import annotations

from vdock import config
from vdock.argtypes import number, path


def add_parser(sub, add_config, triple) -> None:
    p = sub.add_parser("replay", help="re-run a recording (vdock run/sim --record) and report differences")
    p.add_argument("folder", type=path, metavar="FILE.mcap", help="a recording (or an older recording folder)")
    p.add_argument("--tolerance", type=number(0, 1e6), default=1e-4, help="largest difference that counts as equal")
    p.add_argument("--config", type=path, metavar="F", help="replay with this config instead of the recorded one")


def run(args) -> int:
    from vdock.recording import replay

    cfg = config.load(args.config) if args.config else None
    rep = replay(args.folder, cfg, args.tolerance)
    if rep.identical:
        print(f"{rep.cycles} cycles replayed: no differences in features or decisions")
        return 0
    print(f"{rep.cycles} cycles replayed: features differ in {rep.feature_diffs}, decisions in {rep.decision_diffs}; "
          f"first at cycle {rep.first_diff}; max |du_B| {rep.max_du_B_px:.3f} px, max |d dl| {rep.max_ddl_px:.3f} px")
    for e in rep.examples:
        print("  " + e)
    return 1

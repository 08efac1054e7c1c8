"""``vdock undock``: back out of the station to R_g (simulated robot)."""

from __future__ import annotations

from vdock import config
from vdock.argtypes import path
from vdock.errors import InputError
from vdock.fileio import RunFolder, add_force, check_run_dir
from vdock.runlog import RUN_FILES, write_json, write_rows
from vdock.sim.runner import DOCKED_HEADING_DEG, LOG_FIELDS, is_docked_pose, simulate
from vdock.sim.scenario import Scenario


def add_parser(sub, add_config, triple) -> None:
    p = sub.add_parser("undock", help="back out of the station to R_g; refused when not docked")
    p.add_argument("--start", type=triple, default=(0.0, 0.5, 90.0), metavar="X,Y,HEADING_DEG",
                   help="the docked pose (default 0,0.5,90)")
    p.add_argument("--camera", choices=["analytic", "rendered"], default="analytic")
    p.add_argument("--out", type=path, default="runs/undock", metavar="DIR")
    add_force(p)
    add_config(p)


def run(args) -> int:
    cfg = config.load(args.config)
    x, y, h = args.start
    if not is_docked_pose(cfg, x, y, h):
        s = cfg.sim
        raise InputError(f"refused: not docked at ({x:g}, {y:g}, {h:g} deg) (docked means y from "
                         f"{s.park_line_y_cm:g} to {s.park_line_y_cm + s.dock_depth_cm:g} cm, |x| <= "
                         f"{s.entrance_half_width_cm:g} cm and a heading within {s.contact_heading_deg:g} deg of "
                         f"{DOCKED_HEADING_DEG:g}, sim.contact_heading_deg)")
    check_run_dir(args.out, "--out", args.force, RUN_FILES, (args.config,))
    source = None
    if args.camera == "rendered":
        from vdock.sim.rendered_source import RenderedSource
        source = RenderedSource(cfg)
    res = simulate(cfg, Scenario("undock", (x, y, h)), source, args.camera, undock=True)
    with RunFolder(args.out, "--out", RUN_FILES) as out:  # the earlier run stays until this one is done
        write_rows(out.new / "log.csv", res.rows, LOG_FIELDS)
        write_json(out.new / "summary.json", res.summary())
        out.commit(RUN_FILES)
    from vdock.commands.sim_cmd import print_timeline
    print_timeline(res)
    return res.exit_code

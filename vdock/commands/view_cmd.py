"""``vdock view``: what the virtual camera sees from one pose."""

from __future__ import annotations

import math

from vdock import config
from vdock.benchmark import Marker
from vdock.camera_model import VirtualCamera
from vdock.runlog import json_text


def run(args) -> int:
    cfg = config.load(args.config)
    if args.render is not None:  # (an empty name is refused there)
        from vdock.commands.render_view import check_render

        check_render(args.render, args.force, (args.config,))
    x, y, h = args.pose
    f = VirtualCamera(cfg).observe(x, y, math.radians(h), args.servo)
    area = Marker.of(cfg.benchmark).area(x, y)
    d = f.as_dict()
    out = {"pose": {"x_cm": x, "y_cm": y, "heading_deg": h}, "servo_deg": args.servo, "area": area,
           "B_f": d["B_f"], "u_L": d["u_L"], "u_B": d["u_B"], "u_R": d["u_R"], "dl": d["dl"],
           "vertices": d["vertices"]}
    if args.render:
        from vdock.commands.render_view import write_render

        out["render"] = write_render(cfg, x, y, h, args.servo, args.render)
    if args.json:
        print(json_text(out))
    else:
        print(f"pose ({x:g} cm, {y:g} cm, {h:g} deg), servo {args.servo:g} deg, area {area}")
        fmt = lambda v: "not seen" if v is None else f"{v:.2f}"  # noqa: E731
        print(f"  B_f {'yes' if f.B_f else 'no'}")
        for k in ("u_L", "u_B", "u_R"):
            print(f"  {k:3s} {fmt(d[k])} px")
        print(f"  dl  {fmt(d['dl'])} px")
        if args.render:
            print(f"  rendered view: {out['render']}")
    return 0

"""The ``vdock`` command line: parsing, dispatch, and one-line errors.

Every user-facing failure is a :class:`VdockError` (or an argparse error) and
prints one line on stderr with a non-zero exit; no traceback.
"""

from __future__ import annotations

import argparse
import os
import sys

# FFmpeg and OpenCV write their own complaints to stderr; vdock reports one line itself
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")
from typing import Optional, Sequence

from vdock import __version__
from vdock.argtypes import number, triple
from vdock.errors import VdockError, is_ctrl_c
from vdock.fileio import add_force


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def add_light(p: argparse.ArgumentParser) -> None:
    p.add_argument("--light", type=number(0, 1), metavar="S",
                   help="real light of the rendered camera, 0 (ideal colours) to 1 (faded print, warm lamp, "
                        "shade, glare, blur, noise, JPEG); default sim.real_light")


def _add_config(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="F", help="YAML file overriding the built-in config")


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="vdock", description="Visual-servoing docking of a child robot (V marker, pan camera).")
    ap.add_argument("--version", action="version", version=f"vdock {__version__}")
    # also before the subcommand (`vdock --config F sim`); the subcommand's own --config wins
    ap.add_argument("--config", dest="global_config", metavar="F", help="YAML file overriding the built-in config")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    p = sub.add_parser("sim", help="run one simulated docking and write log, summary and plots")
    p.add_argument("--scenario", default="sim1", help="sim1, sim2 or a scenario YAML file (default sim1)")
    p.add_argument("--start", type=triple, metavar="X,Y,HEADING_DEG",
                   help="start pose in cm, cm, deg (overrides the scenario's); write --start=-50,-100,30")
    p.add_argument("--camera", choices=["analytic", "rendered"], default=None,
                   help="feature source: the paper's virtual camera or renderer + detector (default rendered)")
    p.add_argument("--out", default="runs/sim", metavar="DIR", help="output folder (default runs/sim)")
    p.add_argument("--video", metavar="F", help="with --camera rendered: write the annotated camera view")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    add_light(p)
    from vdock.telemetry import add_arguments

    add_arguments(p, pace=True)  # --record needs --camera rendered
    add_force(p)
    _add_config(p)

    p = sub.add_parser("view", help="what the virtual camera sees from a pose")
    p.add_argument("--pose", type=triple, required=True, metavar="X,Y,HEADING_DEG")
    p.add_argument("--servo", type=number(-180, 180), default=0.0, metavar="DEG", help="servo angle, > 0 looks left")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--render", metavar="F", help="also write the rendered camera view (PNG/JPEG)")
    add_force(p)
    _add_config(p)

    p = sub.add_parser("config", help="config tools")
    csub = p.add_subparsers(dest="config_command", metavar="SUBCOMMAND", parser_class=_Parser)
    csub.required = True
    q = csub.add_parser("show", help="print the effective config as YAML")
    _add_config(q)

    from vdock.commands import register_extra

    register_extra(sub, _add_config, triple)
    return ap


def _merge_config(ap: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """``--config`` given before the subcommand counts as given after it; both, differing: refused."""
    given = args.__dict__.pop("global_config", None)
    if given is None:
        return
    own = getattr(args, "config", None)
    if own is not None and own != given:
        ap.error(f"--config given twice ({given} and {own})")
    args.config = given


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    _merge_config(ap, args)
    from vdock import commands

    try:
        return int(commands.dispatch(args) or 0)
    except VdockError as exc:
        sys.stderr.write(f"vdock {args.command}: {exc}\n")
        return exc.exit_code
    except (KeyboardInterrupt, SystemError) as exc:
        if not is_ctrl_c(exc):
            raise
        sys.stderr.write("vdock: interrupted\n")
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())

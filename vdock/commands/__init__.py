"""Implementations of the ``vdock`` subcommands (one module each)."""

from __future__ import annotations

import argparse
import importlib

# command name -> module under vdock.commands with a ``run(args) -> int``
_MODULES = {"sim": "sim_cmd", "view": "view_cmd", "config": "config_cmd"}


def register_extra(sub, add_config, triple) -> None:
    """Hook for subcommands defined next to their implementation."""
    for mod in dict.fromkeys(_EXTRA.values()):
        importlib.import_module(f"vdock.commands.{mod}").add_parser(sub, add_config, triple)


_EXTRA: dict[str, str] = {"detect": "detect_cmd", "marker": "marker_cmd", "undock": "undock_cmd",
                          "eval": "eval_cmd", "run": "run_cmd", "hw": "run_cmd",
                          "replay": "replay_cmd", "video": "video_cmd", "calibrate": "calibrate_cmd",
                          "serve": "serve_cmd", "sweep": "sweep_cmd"}


def dispatch(args: argparse.Namespace) -> int:
    mod = _MODULES.get(args.command) or _EXTRA[args.command]
    return importlib.import_module(f"vdock.commands.{mod}").run(args)

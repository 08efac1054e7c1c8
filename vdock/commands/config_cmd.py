"""``vdock config show``: the effective config as YAML."""

from __future__ import annotations

import sys

from vdock import config


def run(args) -> int:
    cfg = config.load(args.config)
    sys.stdout.write(config.dump_yaml(cfg))
    return 0

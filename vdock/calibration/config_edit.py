"""Set keys in a YAML config file, keeping its other content and comments (ruamel.yaml)."""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Any

from vdock import yamlfile
from vdock.errors import InputError


def set_keys(path: str | Path, values: dict[str, Any]) -> None:
    """Set dotted keys (``"detector.red.hue_lo"``) in the YAML file at ``path`` (created if
    missing); sections that are missing are added, everything else is left as it was."""
    from ruamel.yaml import YAML
    from ruamel.yaml.comments import CommentedMap

    p = Path(path)
    y = YAML()
    y.preserve_quotes = True
    data = None
    if p.exists():
        try:
            data = yamlfile.parse(p.read_text(), round_trip=True)
        except yamlfile.YamlProblem as exc:
            raise InputError(f"--write {p}: {exc}") from None
    if data is None:
        data = CommentedMap()
    if not hasattr(data, "get"):
        raise InputError(f"--write {p}: the top level is not a mapping")
    for key, value in values.items():
        *parents, leaf = key.split(".")
        node = data
        for name in parents:
            child = node.get(name)
            if child is None:
                child = CommentedMap()
                node[name] = child
            elif not hasattr(child, "get"):
                raise InputError(f"--write {p}: {name} is not a mapping")
            node = child
        node[leaf] = value.item() if hasattr(value, "item") else value  # numpy scalars as plain numbers
    # dump in memory first, then replace the file: a failure leaves the old file whole
    buf = io.StringIO()
    y.dump(data, buf)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(buf.getvalue())
    os.replace(tmp, p)


def nested(values: dict[str, Any]) -> dict:
    """Dotted keys -> the nested mapping ``config.from_dict`` takes."""
    out: dict = {}
    for key, value in values.items():
        *parents, leaf = key.split(".")
        node = out
        for name in parents:
            node = node.setdefault(name, {})
        node[leaf] = value
    return out

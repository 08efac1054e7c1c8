"""Set keys in a YAML config file, keeping its other content and comments (ruamel.yaml)."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any, Iterable

from vdock import yamlfile
from vdock.errors import InputError
from vdock.fileio import atomic_write_text, check_output


def _load(p: Path, flag: str):
    """(the YAML round-tripper, the file's top-level mapping; empty when the file is missing)."""
    from ruamel.yaml import YAML
    from ruamel.yaml.comments import CommentedMap

    y = YAML()
    y.preserve_quotes = True
    data = None
    if p.exists():
        try:
            data = yamlfile.parse(p.read_text(encoding="utf-8"), round_trip=True)
        except UnicodeDecodeError:
            raise InputError(f"{flag} {p}: not a text file") from None
        except yamlfile.YamlProblem as exc:
            raise InputError(f"{flag} {p}: {exc}") from None
        except OSError as exc:
            raise InputError(f"{flag} {p}: cannot read ({exc.strerror})") from None
    if data is None:
        data = CommentedMap()
    if not hasattr(data, "get"):
        raise InputError(f"{flag} {p}: the top level is not a mapping")
    return y, data


def check_editable(path: str | Path, keys: Iterable[str], inputs: Iterable = (), flag: str = "--write") -> None:
    """Refuse, before any work, a config file in which :func:`set_keys` could not set ``keys``:
    a folder, a path under a file, a read-only place, a binary or non-YAML file, a key under a
    value that is not a mapping, an input of the command."""
    p = check_output(path, flag, force=False, inputs=inputs, may_exist=True)
    _, data = _load(p, flag)
    _apply(data, {k: None for k in keys}, p, flag)  # on a throwaway copy


def set_keys(path: str | Path, values: dict[str, Any], flag: str = "--write") -> None:
    """Set dotted keys (``"detector.red.hue_lo"``) in the YAML file at ``path`` (created if
    missing); sections that are missing are added, everything else is left as it was.  The file
    is replaced atomically, through a symlink, keeping its mode."""
    p = Path(path)
    y, data = _load(p, flag)
    _apply(data, values, p, flag)
    # dump in memory first, then replace the file: a failure leaves the old file whole
    buf = io.StringIO()
    y.dump(data, buf)
    atomic_write_text(p, buf.getvalue(), flag)


def _apply(data, values: dict[str, Any], p: Path, flag: str) -> None:
    from ruamel.yaml.comments import CommentedMap

    for key, value in values.items():
        *parents, leaf = key.split(".")
        node = data
        for name in parents:
            child = node.get(name)
            if child is None:
                child = CommentedMap()
                node[name] = child
            elif not hasattr(child, "get"):
                raise InputError(f"{flag} {p}: {name} is not a mapping")
            node = child
        node[leaf] = value.item() if hasattr(value, "item") else value  # numpy scalars as plain numbers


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

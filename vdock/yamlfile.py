"""One rule for reading YAML: YAML 1.2 (ruamel.yaml), duplicate keys refused.

Configs, scenario files, camera_info files and the files ``--write`` edits all go
through :func:`parse`, so ``1e3`` is a number everywhere and a key given twice is
an error everywhere, with the line of both.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any


class YamlProblem(ValueError):
    """Why a text is not acceptable YAML, as a short phrase naming the line (and key)."""


MAX_BYTES = 1 << 20  # a config, scenario or camera_info file is a few kB: a bigger "file" is not one (/dev/zero)


def read_text(path: str | Path) -> str:
    """The text of a YAML file (UTF-8), read up to :data:`MAX_BYTES`: a longer one (a device that
    never ends) is a :class:`YamlProblem`; ``OSError`` and ``UnicodeDecodeError`` as ``open`` gives them."""
    with open(path, "rb") as fh:
        data = fh.read(MAX_BYTES + 1)
    if len(data) > MAX_BYTES:
        raise YamlProblem(f"longer than {MAX_BYTES >> 20} MB: not a YAML file of vdock's")
    return data.decode("utf-8")


def brief(value: Any) -> str:
    """A value read from YAML as an error shows it: its repr, cut short. A few lines of aliases
    (``&a [...]``, ``[*a, *a, ...]`` nested) make a list whose whole repr is hundreds of MB."""
    import reprlib

    r = reprlib.Repr()
    r.maxlevel, r.maxlist, r.maxdict, r.maxstring, r.maxother = 2, 4, 4, 60, 60
    return r.repr(value)


def _line(mark: Any) -> str:
    return f"line {mark.line + 1}" if mark is not None else "somewhere"


def parse(text: str, round_trip: bool = False) -> Any:
    """The YAML document in ``text``; ``round_trip`` keeps comments and order (for editing).

    Raises :class:`YamlProblem` for invalid YAML and for a mapping with a key given twice."""
    from ruamel.yaml import YAML
    from ruamel.yaml.constructor import DuplicateKeyError
    from ruamel.yaml.error import YAMLError

    y = YAML(typ="rt" if round_trip else "safe", pure=True)  # pure: the C loader is YAML 1.1
    y.preserve_quotes = round_trip
    try:
        return y.load(text)
    except DuplicateKeyError as exc:
        key = str(exc.problem).split('"')[1] if '"' in str(exc.problem) else "?"
        raise YamlProblem(f"duplicate key {key!r} at {_line(exc.problem_mark)} "
                          f"(first at {_line(exc.context_mark)})") from None
    except YAMLError as exc:
        raise YamlProblem(f"not valid YAML at {_line(getattr(exc, 'problem_mark', None))}") from None
    except (ValueError, TypeError, OverflowError, RecursionError) as exc:  # e.g. a timestamp out of range
        raise YamlProblem(f"not valid YAML ({exc.__class__.__name__})") from None

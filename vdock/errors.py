"""Exceptions that the CLI turns into one-line messages and exit codes.

Anything raised as a :class:`VdockError` is a user-facing problem (bad input,
missing device, ...) and is reported without a traceback.
"""

from __future__ import annotations

from contextlib import contextmanager
from typing import Callable, Iterator, Optional


class VdockError(Exception):
    """A user-facing error: printed as one line, exit code ``exit_code``."""

    exit_code = 2


class ConfigError(VdockError):
    """A config value is unknown, of the wrong type or out of range.

    ``key`` is the dotted path of the culprit (``decision.pid_v.kp``).
    """

    def __init__(self, key: str, message: str, source: str | None = None):
        self.key = key
        self.reason = message
        self.source = source
        where = f"{source}: " if source else ""
        super().__init__(f"config {where}{key}: {message}")


class InputError(VdockError):
    """A file or argument given by the user cannot be used."""


class HardwareError(VdockError):
    """A device failed (lost camera, serial timeout, CAN silence...)."""

    exit_code = 3


class Interrupted(VdockError):
    """Ctrl-C (SIGINT) during work whose partial results are kept: the message says where."""

    exit_code = 130


def is_ctrl_c(exc: Optional[BaseException]) -> bool:
    """Ctrl-C, also as the SystemError a compiled (numba) function returns when the signal
    arrives inside it ("returned a result with an exception set", caused by the KeyboardInterrupt),
    however many compiled calls deep (each wraps the one inside it: a Ctrl-C while numba boxed a
    returned tuple came out 19 deep under the test suite's load, past the 8 once followed)."""
    seen: set = set()
    while exc is not None and id(exc) not in seen:  # (a chain that loops back is no Ctrl-C)
        if isinstance(exc, KeyboardInterrupt):
            return True
        if not isinstance(exc, SystemError):
            return False
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False


_KEPT: list[tuple[str, str]] = []  # (a file kept by a command that did not finish, what to say of it)


def keep_note(path: object, text: str) -> None:
    """``text`` (naming ``path``, a file kept when a command fails or is interrupted: a ``.partial``
    log, an interrupted recording) goes into the one line that ends the command, unless a note
    of that line names ``path`` already (see :func:`with_kept`)."""
    _KEPT.append((str(path), text))


def with_kept(message: str) -> str:
    """``message`` with the notes of :func:`keep_note` it does not name yet (then forgotten): a path
    in the message's notes (after its first "; ") is said; in its head it may be the file that
    failed (``--out o/log.csv.partial: cannot write``), which does not say that it is kept."""
    for path, text in _KEPT:
        if path not in message.partition("; ")[2]:
            message += f"; {text}"
    _KEPT.clear()
    return message


def forget_kept() -> None:
    _KEPT.clear()


@contextmanager
def noted(note: Callable[[], str]) -> Iterator[None]:
    """A vdock error or Ctrl-C raised inside says ``note()`` too, in its one line (where the work
    done so far is kept); Ctrl-C becomes :class:`Interrupted`."""
    try:
        yield
    except (KeyboardInterrupt, SystemError) as exc:
        if not is_ctrl_c(exc):
            raise
        raise Interrupted(f"interrupted; {note()}") from None
    except VdockError as exc:
        exc.args = (f"{exc}; {note()}",)
        raise

"""The ``vdock`` command line: parsing, dispatch, and one-line errors.

Every user-facing failure is a :class:`VdockError` (or an argparse error) and
prints one line on stderr with a non-zero exit; no traceback.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time

# FFmpeg and OpenCV write their own complaints to stderr; vdock reports one line itself
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")
from typing import Optional, Sequence

from vdock import __version__

# (nothing else of vdock at module level: what the parser needs loads in main, where Ctrl-C is
# one line too; a Ctrl-C during `import vdock.cli` would be a traceback)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def add_light(p: argparse.ArgumentParser) -> None:
    from vdock.argtypes import number

    p.add_argument("--light", type=number(0, 1), metavar="S",
                   help="real light of the rendered camera, 0 (ideal colours) to 1 (faded print, warm lamp, "
                        "shade, glare, blur, noise, JPEG); default sim.real_light")


def _add_config(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="F", help="YAML file overriding the built-in config")


def build_parser() -> argparse.ArgumentParser:
    from vdock.argtypes import number, triple
    from vdock.fileio import add_force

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


class _Stdout:
    """The process's stdout.  A write that fails (``> /dev/full``, or a reader gone: ``| head``)
    does not stop the command: what it writes to files is finished (a print inside an atomic
    write discarded the file: ``vdock video F --csv f.csv | true`` left no f.csv), stdout goes to
    /dev/null from there on, and the failure is said at the end in one line (a gone reader
    quietly) by :func:`main`."""

    def __init__(self, stream):
        self._stream = stream
        self.failed: Optional[OSError] = None

    def _lost(self, exc: OSError) -> None:
        if self.failed is None:
            self.failed = exc
        _drop_stdout()

    def write(self, text: str) -> int:
        try:
            return self._stream.write(text)
        except OSError as exc:
            self._lost(exc)
            return len(text)

    def flush(self) -> None:
        try:
            self._stream.flush()
        except OSError as exc:
            self._lost(exc)

    def __getattr__(self, name: str):
        return getattr(self._stream, name)


def _drop_stdout() -> None:
    """Send what stdout still holds to /dev/null: the interpreter's last flush must not fail again."""
    try:
        fd = os.open(os.devnull, os.O_WRONLY)
        os.dup2(fd, sys.__stdout__.fileno())
        os.close(fd)
    except (OSError, AttributeError, ValueError):
        pass


class _Signals:
    """Ctrl-C in the vdock process: the first one stops the command (KeyboardInterrupt, said in
    one line with what was kept); another within 2 s (a double press) is ignored, so what the first
    one keeps is finished (a recording, a log); one that a library swallowed (a KeyboardInterrupt
    raised inside a destructor or weakref callback is only "ignored") is still said, exit 130."""

    def __init__(self):
        self.first: Optional[float] = None
        self.command, self.said = "", False

    def take(self) -> None:
        if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:  # a background job: not ours to catch
            return
        signal.signal(signal.SIGINT, self._on_sigint)
        default_hook = sys.unraisablehook

        def hook(u) -> None:
            if u.exc_type is not None and issubclass(u.exc_type, KeyboardInterrupt):
                return  # (seen by _on_sigint; said when the command ends)
            default_hook(u)

        sys.unraisablehook = hook

    def _on_sigint(self, signum, frame) -> None:
        now = time.monotonic()
        if self.first is not None and now - self.first < 2.0:
            return
        self.first = now
        raise KeyboardInterrupt

    def after(self, rc: int) -> None:
        """From the end of ``main`` to the process's exit: a Ctrl-C then is said, not a traceback."""
        if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
            return

        def late(signum, frame) -> None:
            try:
                sys.stdout.flush()
            except Exception:
                pass
            if rc == 0:
                sys.stderr.write(f"vdock{' ' + self.command if self.command else ''}: interrupted as it "
                                 f"exited; it had finished, its outputs are whole\n")
            sys.stderr.flush()
            os._exit(130 if rc == 0 else rc)

        signal.signal(signal.SIGINT, late)


_signals = _Signals()


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``vdock ARGS``; with ``argv`` None it is the process (its stdout and Ctrl-C are handled here too)."""
    process = argv is None
    stdout = sys.stdout
    if process:
        _signals.take()
        sys.stdout = _Stdout(stdout)
    rc = 130
    try:
        rc = _main(argv)
    except SystemExit as exc:  # argparse (--help, --version, a usage error)
        if not process:
            raise
        rc = exc.code if isinstance(exc.code, int) else int(exc.code is not None)
    finally:
        if process:
            if _signals.first is not None and not _signals.said:  # a Ctrl-C that a library swallowed
                sys.stderr.write(f"vdock {_signals.command}: interrupted as it finished; its outputs are whole\n")
                rc = 130
            _signals.after(rc)  # (from here to the exit)
    if process:
        wrapped, sys.stdout = sys.stdout, stdout
        rc = _flush(stdout, rc)
        lost = getattr(wrapped, "failed", None)
        if lost is not None and not isinstance(lost, BrokenPipeError):  # (a reader gone: quietly)
            sys.stderr.write(f"vdock {_signals.command}: standard output: cannot write ({lost.strerror or lost})\n")
            rc = rc or 2
    return rc


def _flush(stdout, rc: int) -> int:
    """What the command printed, written out here, where a failure is one line."""
    try:
        stdout.flush()
    except BrokenPipeError:  # (`vdock ... | head`): quietly
        _drop_stdout()
    except OSError as exc:
        _drop_stdout()
        sys.stderr.write(f"vdock {_signals.command}: standard output: cannot write ({exc.strerror or exc})\n")
        return rc or 2
    return rc


def _main(argv: Optional[Sequence[str]]) -> int:
    _signals.command, _signals.said = "", True  # (said: the command's last line is written)
    try:  # (the parser imports every command: a second of imports)
        from vdock.errors import VdockError, forget_kept, is_ctrl_c, with_kept

        ap = build_parser()
    except KeyboardInterrupt:
        sys.stderr.write("vdock: interrupted before it started; nothing was written\n")
        return 130
    try:
        args = ap.parse_args(argv)
        _merge_config(ap, args)
        _signals.command = args.command
        forget_kept()
        from vdock import commands

        _signals.said = False
        return int(commands.dispatch(args) or 0)
    except VdockError as exc:
        _signals.said = True
        sys.stderr.write(f"vdock{' ' + _signals.command if _signals.command else ''}: {with_kept(str(exc))}\n")
        return exc.exit_code
    except (KeyboardInterrupt, SystemError) as exc:
        if not is_ctrl_c(exc):
            raise
        _signals.said = True
        if not _signals.command:
            sys.stderr.write("vdock: interrupted before it started; nothing was written\n")
        else:
            sys.stderr.write(f"vdock {_signals.command}: {with_kept('interrupted')}\n")
        return 130
    except BrokenPipeError:  # (`vdock ... | head`): quietly
        _drop_stdout()
        return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())

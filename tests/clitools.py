"""Helpers for tests that run the real ``vdock`` command on real files."""

from __future__ import annotations

import contextlib
import hashlib
import io
import os
import signal
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

import vdock

ROOT = Path(vdock.__file__).resolve().parents[1]  # the vdock under test, for the child processes


def cli(*args, cwd=None) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "vdock.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, env=env)


def marker_clip(path: Path) -> Path:
    """Eight rendered frames of the marker 40 cm in front of the entrance, written to ``path``."""
    import math

    from vdock.config import Config
    from vdock.sim.nuisance import Nuisance
    from vdock.sim.rendered_source import VideoOut
    from vdock.sim.renderer import Renderer

    r = Renderer(Config(), seed=3)
    v = VideoOut(path, (640, 480), 30)
    for k in range(8):
        v.write(r.render(0, -40, math.pi / 2 + math.radians(k - 4) / 4, 0, Nuisance(noise_sigma=2, seed=k)))
    v.close()
    return path


def fresh_python(code: str, timeout: float = 300) -> subprocess.CompletedProcess:
    """``code`` run by a fresh interpreter (nothing compiled or loaded yet) on the vdock under test."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout, env=env)


def cli_here(*args, cwd=None) -> subprocess.CompletedProcess:
    """``vdock args`` run in this process by ``vdock.cli.main``, answered as ``cli`` answers: for a
    refusal vdock makes before any work (an argument, a config or scenario file, an output
    place), or a command a test runs again after a real process of it, where a second interpreter
    adds only its start (~1.7 s, mostly imports); test_bad_input and test_property_cli check
    refusals in-process too.  Warnings are put on stderr as a fresh interpreter shows them, so
    ``refused`` still counts them as lines; an exception escapes to the test, as the traceback a
    process would print would fail it.  Kept to real processes (``cli``): signals, clusters,
    decoding damaged files, and each test's first run of a command."""
    from vdock.cli import main
    argv = [str(a) for a in args]
    out, err = io.StringIO(), io.StringIO()
    here = os.getcwd()
    with warnings.catch_warnings(record=True) as shown:
        warnings.resetwarnings()  # the interpreter's default filters, not pytest's
        for category in (ResourceWarning, ImportWarning, PendingDeprecationWarning, DeprecationWarning):
            warnings.simplefilter("ignore", category)
        warnings.filterwarnings("default", category=DeprecationWarning, module="__main__")
        try:
            os.chdir(cwd or here)
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                try:
                    rc = main(argv)
                except SystemExit as exc:  # argparse
                    rc = exc.code if isinstance(exc.code, int) else int(exc.code is not None)
                    if isinstance(exc.code, str):
                        err.write(exc.code + "\n")  # as the interpreter prints it
        finally:
            os.chdir(here)
    said = "".join(warnings.formatwarning(w.message, w.category, w.filename, w.lineno, w.line) for w in shown)
    return subprocess.CompletedProcess(["vdock", *argv], rc, out.getvalue(), err.getvalue() + said)


def as_from_a_terminal() -> None:
    """``preexec_fn`` for a command a test will interrupt: SIGINT at its default, as a terminal
    starts a job.  A test run started in the background by a script inherits SIGINT ignored
    (POSIX), and Python then sets no KeyboardInterrupt handler in the command: it would run on."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def refused(r: subprocess.CompletedProcess, needle: str) -> None:
    """Exit 2 with one line on stderr that contains ``needle``, no traceback."""
    assert r.returncode == 2, (r.returncode, r.stdout[-500:], r.stderr[-2000:])
    assert "Traceback" not in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert needle in r.stderr, r.stderr


def digest(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def snapshot(folder: Path) -> dict:
    """{relative path: sha256} of every file under ``folder``."""
    return {str(p.relative_to(folder)): digest(p) for p in sorted(Path(folder).rglob("*")) if p.is_file()}


def earlier_run(out, names) -> dict:
    """An earlier run's files (and a file of the user's) in ``out``; returns their snapshot."""
    out.mkdir(parents=True, exist_ok=True)
    for name in (*names, "notes.txt"):
        (out / name).write_text(f"the earlier {name}\n")
    return snapshot(out)


def can_write_in(folder: Path) -> bool:
    try:
        fd, p = tempfile.mkstemp(dir=folder)
    except OSError:
        return False
    os.close(fd)
    os.unlink(p)
    return True


def make_read_only(folder: Path) -> bool:
    """Make ``folder`` unwritable, also for root (mode 555, then the immutable attribute);
    False when this machine cannot."""
    folder.chmod(0o555)
    if can_write_in(folder):
        subprocess.run(["chattr", "+i", str(folder)], capture_output=True)
    return not can_write_in(folder)


def undo_read_only(folder: Path) -> None:
    subprocess.run(["chattr", "-i", str(folder)], capture_output=True)
    folder.chmod(0o755)


def folder_recording(mcap: Path, folder: Path) -> Path:
    """The recording folder of earlier versions (``frames.mkv`` FFV1, ``cycles.csv`` with the
    folder format's columns in its order, ``config.yaml``), made from an MCAP recording."""
    import cv2

    from vdock.config import dump_yaml
    from vdock.recording import REC_FIELDS
    from vdock.runlog import CsvLog
    from vdock.telemetry.mcap_read import McapRecording

    rec = McapRecording(mcap)
    d = Path(folder)
    d.mkdir(parents=True)
    (d / "config.yaml").write_text(dump_yaml(rec.config))
    video = None
    log = CsvLog(d / "cycles.csv", REC_FIELDS, digits=17)  # exact, as the folder format wrote it
    try:
        for img, row in rec.frames():
            if video is None:
                video = cv2.VideoWriter(str(d / "frames.mkv"), cv2.VideoWriter_fourcc(*"FFV1"), 10.0,
                                        (img.shape[1], img.shape[0]))
            video.write(img)
            log.write({k: row[k] for k in REC_FIELDS})
    finally:
        log.close()
        rec.close()
        if video is not None:
            video.release()
    return d

"""Helpers for tests that run the real ``vdock`` command on real files."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import vdock

ROOT = Path(vdock.__file__).resolve().parents[1]  # the vdock under test, for the child processes


def cli(*args, cwd=None) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "vdock.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, env=env)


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

"""A write that fails (a full disk, a file grown past its limit, a stdout that cannot be written)
is one line naming the user's file, exit 2, and leaves no temporary or empty file; a ``.partial``
file that holds what was logged may stay, and then the line names it.

The commands run as real ``vdock`` processes whose files cannot grow past a few kB
(``RLIMIT_FSIZE``: a write beyond fails with EFBIG, "File too large", as a write on a full disk
fails with ENOSPC; both are the same failed write to vdock, and this needs no root nor a mount)."""

import os
import resource
import subprocess
import sys

import pytest
from clitools import ROOT, earlier_run, marker_clip, snapshot

from vdock.runlog import SIM_FILES

TOO_LARGE = "cannot write (File too large)"


def _vdock_limited(limit_bytes: int, *args, stdout=subprocess.PIPE) -> subprocess.CompletedProcess:
    """``vdock args`` in a process that cannot write a file past ``limit_bytes``."""
    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return subprocess.run([sys.executable, "-m", "vdock.cli", *map(str, args)], stdout=stdout,
                          stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)},
                          preexec_fn=limit, timeout=300)


def _one_line(r: subprocess.CompletedProcess, needle: str) -> None:
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert "Traceback" not in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert needle in r.stderr, r.stderr


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    """Eight frames of the marker 40 cm in front of the entrance."""
    return marker_clip(tmp_path_factory.mktemp("clip") / "at40.avi")


@pytest.mark.parametrize("flag, name, why", [("--csv", "f.csv", TOO_LARGE), ("--record", "f.mcap", TOO_LARGE),
                                             ("--out", "f.mp4", "cannot write (only 0 of its 8 frames"),
                                             ("--out", "f.avi", "cannot write (only 0 of its 8 frames")])
def test_video_outputs_that_cannot_be_written(clip, tmp_path, flag, name, why):
    """Each output of `vdock video` on a full disk: its flag and the user's name (not a temporary
    one: the annotated video said `--video .f.mp4.1a2b3c4d.tmp.mp4 ... (use .mp4 or .avi)`, the
    CSV and the recording were tracebacks, the recording left a hidden unfinished file).  OpenCV's
    writer says nothing when a write fails: the video is read back (on a full disk the line then
    says "No space left on device"; a file-size limit leaves room for that probe)."""
    out = tmp_path / name
    r = _vdock_limited(300, "video", clip, flag, out)
    _one_line(r, f"{flag} {out}: {why}")
    left = sorted(p.name for p in tmp_path.iterdir())
    partial = tmp_path / f"{name}.partial"
    if flag == "--record" and partial.exists():  # what was recorded before the write failed, said
        assert left == [partial.name] and f"the recording up to the failure is in {partial}" in r.stderr, r.stderr
    else:
        assert left == [], left


def test_sim_log_that_cannot_be_written(tmp_path):
    """The log of `vdock sim` on a full disk: one line naming it (was a traceback in runlog.py);
    a log with nothing in it is not left (nor the folder made for it), one with rows is kept and
    said, and an earlier run in the folder stays whole."""
    out = tmp_path / "o"
    r = _vdock_limited(0, "sim", "--camera", "analytic", "--out", out, "--no-plots")
    _one_line(r, f"--out {out / 'log.csv.partial'}: {TOO_LARGE}")
    assert not out.exists()
    before = earlier_run(out, SIM_FILES)
    r = _vdock_limited(8192, "sim", "--camera", "analytic", "--out", out, "--no-plots", "--force")
    partial = out / "log.csv.partial"
    _one_line(r, f"--out {partial}: {TOO_LARGE}; the log so far is in {partial}")
    assert {k: v for k, v in snapshot(out).items() if k != partial.name} == before
    assert partial.read_text().startswith("t_s,") and partial.read_text().count("\n") > 10


def test_marker_that_cannot_be_written(tmp_path):
    """matplotlib's PDF writer, failing to write, raised an AttributeError: still the one line."""
    out = tmp_path / "m.pdf"
    r = _vdock_limited(4096, "marker", "--out", out)
    _one_line(r, f"--out {out}: {TOO_LARGE}")
    assert list(tmp_path.iterdir()) == []


def test_eval_outputs_that_cannot_be_written(tmp_path):
    """Nothing written: no empty runs.csv.partial left (nor the folder).  The plots not written:
    named as the user's files (not the staging folder's), the finished runs kept and said, and no
    word of an earlier run in a folder that had none."""
    out = tmp_path / "e"
    r = _vdock_limited(0, "eval", "--runs", "2", "--camera", "analytic", "--out", out)
    _one_line(r, f"--out {out / 'runs.csv.partial'}: {TOO_LARGE}")
    assert not out.exists()
    r = _vdock_limited(4096, "eval", "--runs", "2", "--camera", "analytic", "--out", out)
    _one_line(r, f"--out {out / 'eval_map.png'}: {TOO_LARGE}; the finished runs are in {out / 'runs.csv.partial'}")
    assert "earlier run" not in r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["runs.csv.partial"]


@pytest.mark.parametrize("args", [("config", "show"), ("view", "--pose=0,-100,90")])
def test_stdout_that_cannot_be_written(args):
    """`vdock config show > /dev/full`: one line, exit 2 (was an OSError traceback)."""
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full here")
    with open("/dev/full", "w") as full:
        r = subprocess.run([sys.executable, "-m", "vdock.cli", *args], stdout=full, stderr=subprocess.PIPE,
                           text=True, env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=120)
    _one_line(r, f"vdock {args[0]}: standard output: cannot write (No space left on device)")


def test_stdout_closed_early_is_quiet():
    """`vdock config show | head -1`: the reader gone, vdock ends quietly (no BrokenPipe traceback,
    no "Exception ignored" as the interpreter exits)."""
    p = subprocess.Popen([sys.executable, "-m", "vdock.cli", "config", "show"], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    p.stdout.close()  # before vdock writes a byte: its first write finds no reader
    err = p.stderr.read()
    p.wait(timeout=120)
    assert p.returncode == 0 and err == "", (p.returncode, err)


@pytest.mark.parametrize("stdout", ["closed", "/dev/full"])
def test_a_stdout_that_fails_does_not_lose_the_files(tmp_path, clip, stdout):
    """`vdock video F --csv f.csv | true` (or `> /dev/full`): the summary line is printed inside the
    CSV's atomic write, and its failure discarded the finished f.csv (exit 0 for the gone reader).
    Now the command finishes its files; a full stdout is said in one line at the end, exit 2."""
    if stdout == "/dev/full" and not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full here")
    csv = tmp_path / "f.csv"
    args = [sys.executable, "-m", "vdock.cli", "video", str(clip), "--csv", str(csv)]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    if stdout == "closed":
        p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        p.stdout.close()  # the reader gone before vdock prints
        err = p.stderr.read()
        p.wait(timeout=300)
        assert p.returncode == 0 and "Traceback" not in err, err
    else:
        with open("/dev/full", "w") as full:
            r = subprocess.run(args, stdout=full, stderr=subprocess.PIPE, text=True, env=env, timeout=300)
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        assert r.stderr.splitlines()[-1] == "vdock video: standard output: cannot write (No space left on device)"
    assert csv.is_file() and len(csv.read_text().splitlines()) == 9  # the header and the 8 frames


def test_run_log_that_cannot_be_written(tmp_path):
    """`vdock run`'s log on a full disk mid-run: one line (was an OSError traceback out of the
    real-time loop), the base stopped as for any failure, and the rows logged kept and said."""
    (tmp_path / "near.yaml").write_text("start: [0, -60, 90]\n")
    out = tmp_path / "o"
    r = _vdock_limited(2048, "run", "--backend", "sim", "--fast", "--scenario", tmp_path / "near.yaml", "--out", out)
    partial = out / "log.csv.partial"
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert r.stderr.splitlines()[-1] == (f"vdock run: --out {partial}: {TOO_LARGE}; "
                                         f"what it logged is kept in {partial}"), r.stderr
    assert sorted(q.name for q in out.iterdir()) == ["log.csv.partial"] and partial.stat().st_size > 0

"""An interrupted command loses nothing: the earlier run in its --out folder stays whole until
the new run's files replace it, and what the new run had finished is kept in ``<name>.partial``."""

import csv
import json
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest
from clitools import ROOT, as_from_a_terminal, cli, cli_here, earlier_run, snapshot

from vdock.errors import InputError
from vdock.fileio import RunFolder
from vdock.runlog import EVAL_FILES, SIM_FILES


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _start(*args) -> subprocess.Popen:
    """The vdock command in its own process group (as a shell runs a foreground job)."""
    return subprocess.Popen([sys.executable, "-m", "vdock.cli", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)},
                            start_new_session=True, preexec_fn=as_from_a_terminal)


def _wait_for_rows(path, n: int, p: subprocess.Popen, timeout_s: float = 120) -> None:
    deadline = time.monotonic() + timeout_s
    while not (path.is_file() and len(path.read_text().splitlines()) > n):
        assert p.poll() is None, p.communicate()
        assert time.monotonic() < deadline, f"{path} never had {n} rows"
        time.sleep(0.05)


def _ctrl_c(p: subprocess.Popen, group: bool, sig: int = signal.SIGINT) -> tuple[str, str]:
    """SIGINT to the process (``kill -INT``) or to its whole group (Ctrl-C in a terminal)."""
    if group:
        os.killpg(p.pid, sig)
    else:
        p.send_signal(sig)
    return p.communicate(timeout=60)


def _one_line(p: subprocess.Popen, err: str, code: int, needle: str) -> None:
    assert p.returncode == code, (p.returncode, err[-2000:])
    assert "Traceback" not in err and err.count("\n") == 1 and needle in err, err


@pytest.mark.parametrize("jobs, group, sig", [(2, True, signal.SIGINT), (1, False, signal.SIGTERM)],
                         ids=["Ctrl-C", "kill"])
def test_eval_force_interrupted_keeps_the_earlier_run_and_the_finished_runs(tmp_path, jobs, group, sig):
    out = tmp_path / "o"
    before = earlier_run(out, EVAL_FILES)
    p = _start("eval", "--runs", "400", "--jobs", jobs, "--out", out, "--force")
    partial = out / "runs.csv.partial"
    _wait_for_rows(partial, 3, p)
    _, err = _ctrl_c(p, group, sig)
    _one_line(p, err, 130, "vdock eval: interrupted; ")
    kept = _rows(partial)
    assert f"{len(kept)} finished runs kept in {partial}" in err, err
    assert 3 <= len(kept) < 400 and all(r["docked"] in ("0", "1") and r["t_s"] for r in kept)
    assert {k: v for k, v in snapshot(out).items() if k != partial.name} == before  # the earlier run, whole
    if sig == signal.SIGINT:  # the next run (with --force) replaces both: the earlier run's files and the partial
        again = cli_here("eval", "--runs", "2", "--out", out, "--force")  # in-process
        assert again.returncode == 0, again.stderr
        assert sorted(q.name for q in out.iterdir()) == ["eval_errors.png", "eval_map.png", "notes.txt",
                                                         "report.json", "runs.csv"]
        assert len(_rows(out / "runs.csv")) == 2


def test_sim_force_interrupted_keeps_the_earlier_run_and_the_log_so_far(tmp_path):
    out = tmp_path / "o"
    before = earlier_run(out, SIM_FILES)
    p = _start("sim", "--camera", "rendered", "--start=10,-300,95", "--out", out, "--force")
    partial = out / "log.csv.partial"
    _wait_for_rows(partial, 3, p)
    _, err = _ctrl_c(p, group=True)
    _one_line(p, err, 130, f"vdock sim: interrupted; the log so far is in {partial}")
    assert len(_rows(partial)) >= 3
    assert {k: v for k, v in snapshot(out).items() if k != partial.name} == before


def test_run_folder_commit_keeps_symlink_and_mode_and_leaves_other_files(tmp_path):
    real = tmp_path / "elsewhere" / "log.csv"
    real.parent.mkdir()
    real.write_text("old\n")
    real.chmod(0o640)
    out = tmp_path / "o"
    out.mkdir()
    (out / "log.csv").symlink_to(real)
    (out / "summary.json").write_text("{}")
    (out / "plot.png").write_text("old plot")
    (out / "theirs.txt").write_text("x")
    with RunFolder(out, "--out", ("log.csv", "summary.json", "plot.png")) as folder:
        folder.partial("log.csv").write_text("new\n")
        (folder.new / "summary.json").write_text('{"new": 1}')
        assert real.read_text() == "old\n" and (out / "summary.json").read_text() == "{}"  # nothing replaced yet
        assert folder.commit(["log.csv", "summary.json"]) == [out / "log.csv", out / "summary.json"]
        assert (out / "log.csv").is_symlink() and real.read_text() == "new\n"
        assert stat.S_IMODE(real.stat().st_mode) == 0o640
        assert (out / "summary.json").read_text() == '{"new": 1}'
    assert sorted(q.name for q in out.iterdir()) == ["log.csv", "summary.json", "theirs.txt"]  # no staging left
    with RunFolder(out, "--out", ("log.csv",)) as folder, pytest.raises(InputError, match="log.csv"):
        folder.commit(["log.csv"])  # nothing written: said, nothing changed
    assert real.read_text() == "new\n"


def test_eval_force_with_an_output_that_cannot_be_replaced(tmp_path):
    """An earlier report that cannot be replaced (immutable): one line, and the earlier run whole."""
    out = tmp_path / "o"
    before = earlier_run(out, EVAL_FILES)
    report = out / "report.json"
    if subprocess.run(["chattr", "+i", str(report)], capture_output=True).returncode != 0:
        pytest.skip("cannot make a file immutable here")
    try:
        r = cli("eval", "--runs", "3", "--out", out, "--force")
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr
        assert f"{report}: cannot replace it" in r.stderr, r.stderr
        assert {k: v for k, v in snapshot(out).items() if not k.endswith(".partial")} == before
        assert not list(out.glob(".vdock-new-*"))
    finally:
        subprocess.run(["chattr", "-i", str(report)], capture_output=True)


def test_sweep_force_interrupted_mid_point_keeps_the_earlier_sweep_then_resumes(tmp_path):
    """Ctrl-C during the second point of a sweep that replaces another (--force): the earlier sweep's
    results, plot and points stay, the finished point and the point's finished runs are kept; the
    resume computes only that point and then removes the earlier sweep's files."""
    out = tmp_path / "sw"
    assert cli("sweep", "--set", "decision.pid_w.kp=0.003,0.008", "--runs", "2", "--out", out).returncode == 0
    before = snapshot(out)
    second = ["--set", "failure.max_retries=1,3", "--runs", "40", "--seed", "4", "--out", out]
    p = _start("sweep", *second, "--force")
    deadline = time.monotonic() + 120

    def second_point() -> list:  # the partial runs of a point not yet done (not the first's, just done)
        done = {q.stem for q in (out / "points").glob("*.json")}
        return [q for q in (out / "points").glob("*.csv.partial") if q.name.partition(".")[0] not in done]

    pending: list = []  # (one listing, used as it was seen: a second one can miss a file just renamed)
    while not pending:
        assert p.poll() is None and time.monotonic() < deadline, p.communicate()
        if len([q for q in (out / "points").glob("*.json") if not q.name.startswith(".")]) == 3:  # (not a
            # JSON being written: its temporary name ends in .json too, and a Ctrl-C then lands between points)
            pending = second_point()
        if not pending:
            time.sleep(0.05)
    partial = pending[0]
    _wait_for_rows(partial, 2, p)
    _, err = _ctrl_c(p, group=True)
    _one_line(p, err, 130, "vdock sweep: interrupted; ")
    assert "finished runs kept in" in err and str(partial) in err, err
    assert f"; 1 of 2 points done in {out} (the same command resumes)" in err, err
    now = snapshot(out)
    assert {k: v for k, v in now.items() if k in before and k != "sweep.json"} == \
        {k: v for k, v in before.items() if k != "sweep.json"}  # the earlier results, plot and points
    resumed = cli_here("sweep", *second)  # in-process; the new sweep is now the folder's: no --force needed
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert "1 computed, 1 reused" in resumed.stdout, resumed.stdout
    names = sorted(q.name for q in out.iterdir())
    assert names == ["points", "results.csv", "results.json", "sweep.json", "sweep_failure.max_retries.png"]
    record = json.loads((out / "sweep.json").read_text())
    assert {q.name for q in (out / "points").iterdir()} == {f"{q['id']}.{x}" for q in record["points"]
                                                            for x in ("json", "csv")}
    assert "replaces" not in record


def test_sweep_ctrl_c_between_a_points_runs_and_its_json_says_the_points_done(tmp_path, monkeypatch):
    """Ctrl-C while a finished point's JSON is written (CI met it once: outside the point's own note,
    it said only "vdock: interrupted"): the one line says how many points are done and that the
    same command resumes; the resume then computes that point again."""
    import vdock.commands.sweep_cmd as sweep_cmd

    out = tmp_path / "sw"

    def write_json_then_ctrl_c(path, obj):
        if path.parent.name == "points":
            raise KeyboardInterrupt
        return real_write_json(path, obj)

    real_write_json = sweep_cmd.write_json
    args = ["sweep", "--set", "failure.max_retries=1,3", "--runs", "1", "--out", out]
    monkeypatch.setattr(sweep_cmd, "write_json", write_json_then_ctrl_c)
    r = cli_here(*args)
    assert r.returncode == 130, r.stderr
    assert r.stderr == f"vdock sweep: interrupted; 0 of 2 points done in {out} (the same command resumes)\n"
    monkeypatch.setattr(sweep_cmd, "write_json", real_write_json)
    again = cli_here(*args)
    assert again.returncode == 0 and "2 computed, 0 reused" in again.stdout, again.stderr


def test_ctrl_c_inside_a_compiled_function_ends_an_eval_not_only_its_run(monkeypatch):
    """A run that raises is recorded as a failed run, but a Ctrl-C that comes out of a compiled
    function as a SystemError is still Ctrl-C: it ends the eval instead of failing one run."""
    from vdock.sim import evaluation

    def interrupted(args):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as ki:
            raise SystemError("CPUDispatcher(<function banded_runs>) returned a result with an exception set") from ki

    monkeypatch.setattr(evaluation, "run_one", interrupted)
    with pytest.raises(SystemError) as caught:
        evaluation.run_one_recorded((0, 0, {}, {}))
    assert isinstance(caught.value.__cause__, KeyboardInterrupt)


def test_ctrl_c_inside_a_compiled_function_is_an_interrupt_too():
    """Ctrl-C that lands inside a numba function comes out as SystemError ("returned a result with
    an exception set") caused by the KeyboardInterrupt: still an interrupt, with its note, not a
    traceback (the sim test above met it once); any other SystemError goes on."""
    from vdock.errors import Interrupted, noted

    def compiled_call_interrupted():
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as ki:
            raise SystemError("CPUDispatcher(<function banded_runs>) returned a result with an exception set") from ki

    with pytest.raises(Interrupted, match="interrupted; the log so far is in x"):
        with noted(lambda: "the log so far is in x"):
            compiled_call_interrupted()
    with pytest.raises(SystemError), noted(lambda: "x"):
        raise SystemError("something else")


def test_ctrl_c_two_compiled_calls_deep_is_an_interrupt_too():
    """A compiled function that calls another (numba's dispatcher runs Python to box a returned
    array) wraps the inner SystemError in its own: the sim test above met a Ctrl-C that came out
    so (a traceback, exit 1).  The cause chain is followed; a SystemError with no Ctrl-C in its
    chain still goes on."""
    from vdock.errors import Interrupted, is_ctrl_c, noted

    def nested():
        try:
            try:
                raise KeyboardInterrupt
            except KeyboardInterrupt as ki:
                raise SystemError("CPUDispatcher(<function plan_profiles>) returned a result with an exception set") \
                    from ki
        except SystemError as inner:
            raise SystemError("CPUDispatcher(<function refine_profiles>) returned a result with an exception set") \
                from inner

    with pytest.raises(Interrupted, match="interrupted; the log so far is in x"):
        with noted(lambda: "the log so far is in x"):
            nested()
    try:
        raise SystemError("outer") from ValueError("not a Ctrl-C")
    except SystemError as exc:
        assert not is_ctrl_c(exc)


def test_ctrl_c_any_number_of_compiled_calls_deep_is_an_interrupt():
    """Under the suite's parallel load a Ctrl-C came out as 19 nested SystemErrors (numba boxing a
    returned tuple), a traceback where 8 levels were followed; a chain that loops is no Ctrl-C."""
    from vdock.errors import is_ctrl_c

    exc: BaseException = KeyboardInterrupt()
    for k in range(19):
        outer = SystemError(f"CPUDispatcher(<function f{k}>) returned a result with an exception set")
        outer.__cause__ = exc
        exc = outer
    assert is_ctrl_c(exc)
    a, b = SystemError("a"), SystemError("b")
    a.__cause__, b.__cause__ = b, a
    assert not is_ctrl_c(a)


# --- Ctrl-C at the edges of a command, and what an interrupted recording keeps ----------------------

def test_ctrl_c_while_vdock_loads_is_one_line(tmp_path):
    """Ctrl-C while the parser loads the commands (numpy just mapped: the imports under way) was a
    KeyboardInterrupt traceback through cli.py and telemetry/__init__.py: now one line, exit 130."""
    p = _start("view", "--pose=0,-100,90", "--render", tmp_path / "v.png")
    maps = Path(f"/proc/{p.pid}/maps")
    if not maps.exists():
        p.kill()
        pytest.skip("no /proc here")
    deadline = time.monotonic() + 60
    while "_multiarray_umath" not in maps.read_text():
        assert p.poll() is None and time.monotonic() < deadline, p.communicate()
        time.sleep(0.002)
    _, err = _ctrl_c(p, group=True)
    assert p.returncode == 130 and "Traceback" not in err and err.count("\n") == 1, (p.returncode, err)
    assert "vdock: interrupted before it started; nothing was written" in err or "vdock view: interrupted" in err
    assert list(tmp_path.iterdir()) == []


def test_ctrl_c_as_the_process_exits_is_one_line_too():
    """A Ctrl-C after the command is done (the interpreter exiting) printed "Exception ignored in:
    <function WeakValueDictionary...> KeyboardInterrupt" and exited 0; a Ctrl-C a library swallows
    (raised in a destructor) was lost.  Both: one line, exit 130, the outputs whole."""
    from clitools import fresh_python

    # (SIGINT as from a terminal: a suite run as a background job inherits it ignored)
    after = fresh_python("import os, signal, sys, time\n"
                         "signal.signal(signal.SIGINT, signal.SIG_DFL)\n"
                         "sys.argv = ['vdock', 'config', 'show']\n"
                         "from vdock.cli import main\n"
                         "rc = main()\n"
                         "os.kill(os.getpid(), signal.SIGINT)\n"
                         "time.sleep(5)\n"
                         "sys.exit(rc)\n")
    assert after.returncode == 130 and "camera:" in after.stdout, after
    assert after.stderr == "vdock config: interrupted as it exited; it had finished, its outputs are whole\n", after
    swallowed = fresh_python("import os, signal, sys\n"
                             "signal.signal(signal.SIGINT, signal.SIG_DFL)\n"
                             "sys.argv = ['vdock', 'config', 'show']\n"
                             "import vdock.commands.config_cmd as c\n"
                             "real = c.run\n"
                             "class Late:\n"
                             "    def __del__(self):\n"
                             "        os.kill(os.getpid(), signal.SIGINT)\n"
                             "        for _ in range(100000): pass\n"
                             "def run(args):\n"
                             "    Late()\n"
                             "    return real(args)\n"
                             "c.run = run\n"
                             "from vdock.cli import main\n"
                             "sys.exit(main())\n")
    assert swallowed.returncode == 130, swallowed
    assert swallowed.stderr == "vdock config: interrupted as it finished; its outputs are whole\n", swallowed


@pytest.mark.parametrize("presses", [1, 2], ids=["Ctrl-C", "double Ctrl-C"])
def test_interrupted_recording_with_force_keeps_the_earlier_one(tmp_path, presses):
    """`--record r.mcap --force` interrupted: the earlier recording stays whole (it became the
    interrupted run's partial one), what was recorded is finished in r.mcap.partial (a readable
    MCAP), and the line says so; a double Ctrl-C (0.02 s apart) left a hidden unfinished file
    and named neither the recording nor the log."""
    from vdock.telemetry.mcap_read import McapRecording

    rec = tmp_path / "r.mcap"
    rec.write_bytes(b"the earlier field recording")
    out = tmp_path / "o"
    p = _start("sim", "--camera", "rendered", "--start=10,-300,95", "--out", out, "--no-plots",
               "--record", rec, "--force")
    _wait_for_rows(out / "log.csv.partial", 3, p)
    os.killpg(p.pid, signal.SIGINT)
    if presses == 2:
        time.sleep(0.02)
        os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=60)
    partial = tmp_path / "r.mcap.partial"
    _one_line(p, err, 130, f"vdock sim: interrupted; the log so far is in {out / 'log.csv.partial'}; "
                           f"the recording so far is in {partial}")
    assert rec.read_bytes() == b"the earlier field recording"
    assert sorted(q.name for q in tmp_path.iterdir()) == ["o", "r.mcap", "r.mcap.partial"]  # nothing hidden
    recording = McapRecording(partial)
    try:
        assert sum(1 for _ in recording.frames()) >= 3
    finally:
        recording.close()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["Ctrl-C", "SIGTERM"])
def test_vdock_run_interrupted_keeps_the_earlier_recording(tmp_path, sig):
    """`vdock run --record r.mcap --force` stopped by a signal: the loop's own handler ends the run
    as a run, so its recording was closed as a finished one and replaced the earlier field
    recording.  Now it is kept finished in r.mcap.partial, and the earlier one stays whole."""
    from vdock.telemetry.mcap_read import McapRecording

    rec = tmp_path / "r.mcap"
    rec.write_bytes(b"the earlier field recording")
    out = tmp_path / "o"
    p = _start("run", "--backend", "sim", "--out", out, "--record", rec, "--force")
    _wait_for_rows(out / "log.csv.partial", 5, p)
    os.killpg(p.pid, sig)
    said, err = p.communicate(timeout=60)
    assert p.returncode == 130 and "Traceback" not in err, err
    partial = tmp_path / "r.mcap.partial"
    assert rec.read_bytes() == b"the earlier field recording"
    assert f"interrupted (SIGINT/SIGTERM): base stopped, not docked; the recording so far is in {partial}" in said
    recording = McapRecording(partial)
    try:
        assert sum(1 for _ in recording.frames()) >= 3
    finally:
        recording.close()


def test_record_refuses_an_interrupted_recording_unless_forced(tmp_path):
    rec = tmp_path / "r.mcap"
    (tmp_path / "r.mcap.partial").write_bytes(b"what an interrupted run recorded")
    r = cli_here("sim", "--out", tmp_path / "o", "--record", rec)
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert f"{tmp_path / 'r.mcap.partial'} exists (an interrupted recording); add --force" in r.stderr
    assert (tmp_path / "r.mcap.partial").read_bytes() == b"what an interrupted run recorded"


def _ctrl_c_in(monkeypatch, module, name):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt
    monkeypatch.setattr(module, name, interrupted)


def test_sim_interrupted_while_writing_its_outputs_names_the_log(tmp_path, monkeypatch):
    """Ctrl-C once the run is done, while its plots are written (past the run's own note): the line
    said only "vdock: interrupted" though the whole log was kept in log.csv.partial."""
    import vdock.plots

    _ctrl_c_in(monkeypatch, vdock.plots, "run_plots")
    out = tmp_path / "o"
    r = cli_here("sim", "--camera", "analytic", "--start=10,-110,95", "--out", out)
    assert r.returncode == 130, r.stderr
    assert r.stderr == f"vdock sim: interrupted; what it logged is kept in {out / 'log.csv.partial'}\n"
    assert sorted(q.name for q in out.iterdir()) == ["log.csv.partial"]


def test_eval_interrupted_after_its_runs_speaks_of_an_earlier_run_only_if_there_was_one(tmp_path, monkeypatch):
    """Ctrl-C after the last run, in a new folder, said "the earlier run in ek is unchanged"."""
    import vdock.plots

    _ctrl_c_in(monkeypatch, vdock.plots, "eval_plots")
    fresh = tmp_path / "ek"
    r = cli_here("eval", "--runs", "2", "--camera", "analytic", "--out", fresh)
    assert r.returncode == 130, r.stderr
    assert r.stderr == f"vdock eval: interrupted; the finished runs are in {fresh / 'runs.csv.partial'}\n"
    again = tmp_path / "again"
    before = earlier_run(again, EVAL_FILES)
    r = cli_here("eval", "--runs", "2", "--camera", "analytic", "--out", again, "--force")
    assert r.returncode == 130 and f"the earlier run in {again} is unchanged; the finished runs are in" in r.stderr
    assert {k: v for k, v in snapshot(again).items() if not k.endswith(".partial")} == before

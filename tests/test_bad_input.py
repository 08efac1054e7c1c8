"""Issue 12 (part B): bad numbers, configs, scenarios and recordings are refused in one line
(exit 2, or 3 for a device), never a traceback, never a NaN in the output."""

import json

import pytest

from vdock.cli import main


def _run(capsys, *argv):
    """Run the CLI in-process; the exit code and what it printed."""
    try:
        rc = main(list(argv))
    except SystemExit as exc:  # argparse
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


def _refused(capsys, *argv, needle=""):
    rc, out, err = _run(capsys, *argv)
    assert rc == 2, (rc, out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert needle in lines[0], lines[0]
    return lines[0]


# ------------------------------------------------------------------ numbers on the command line
@pytest.mark.parametrize("argv,needle", [
    (["view", "--pose=0,-100,90", "--servo=inf"], "--servo"),
    (["view", "--pose=0,-100,90", "--servo=nan", "--json"], "--servo"),
    (["view", "--pose=nan,-100,90"], "--pose"),
    (["view", "--pose=1e308,-100,90"], "--pose"),
    (["eval", "--runs", "1", "--seed", "-5"], "--seed"),
    (["eval", "--runs", "1", "--kick-max-deg", "1e308"], "--kick-max-deg"),
    (["eval", "--runs", "1", "--noise-px", "nan", "--json"], "--noise-px"),
    (["eval", "--runs", "0"], "--runs"),
    (["eval", "--runs", "1", "--drop", "2"], "--drop"),
    (["run", "--backend", "sim", "--max-time", "-5"], "--max-time"),
    (["run", "--backend", "sim", "--max-time", "nan"], "--max-time"),
    (["replay", "somewhere", "--tolerance", "nan"], "--tolerance"),
])
def test_bad_numbers_are_refused_by_argparse(capsys, tmp_path, argv, needle):
    _refused(capsys, *argv, needle=needle)


def test_config_before_the_subcommand(capsys, tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("decision: {l_set_px: 77}\nsim: {t_max_s: 5}\n")
    rc, out, _ = _run(capsys, "--config", str(f), "config", "show")
    assert rc == 0 and "l_set_px: 77.0" in out
    rc, out, _ = _run(capsys, "--config", str(f), "sim", "--camera", "analytic", "--no-plots",
                      "--out", str(tmp_path / "o"))
    assert rc == 12 and "t_max = 5 s" in out  # the file's 5 s limit was used
    _refused(capsys, "--config", str(f), "config", "show", "--config", str(tmp_path / "other.yaml"),
             needle="--config given twice")

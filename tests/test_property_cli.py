"""Issue 12's property: whatever a user feeds any command, it answers as the README says.

Random configs, scenario files, command-line numbers (nan, inf, huge, negative, words) and
file kinds (missing, folder, zero-byte, truncated, wrong type, read-only, symlink, dangling
symlink) go to every command, in-process (``vdock.cli.main``).  Each call must

- end with an exit code the README documents (0; 1 for replay's differences; 2 bad input;
  3 device; 10-15 a failed docking), never an exception (a traceback);
- say a refusal (2 or 3) in at most one line on stderr (besides warnings and notes of an image
  skipped; detect: one line per bad image);
- leave every file that existed before unchanged (content, mtime, link), except the one a
  ``--write``/``--force`` names;
- print strict JSON with ``--json``.

The examples are derandomized (the same each run) and bounded so the file runs in well under
a minute; ``VDOCK_EXPLORE=1`` draws new, ten times as many examples to hunt for new failures.

Part A of issue 12 (existing outputs refused unless ``--force``) has its own family at the end:
an output that exists is kept.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import json
import math
import os
import shutil
import stat
import tempfile
import typing
from pathlib import Path

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from vdock import config as config_mod
from vdock.cli import main

EXPLORE = os.environ.get("VDOCK_EXPLORE") == "1"
DOCUMENTED = {0, 2, 3, 10, 11, 12, 13, 14, 15}


def _settings(n: int):
    return settings(max_examples=n * (10 if EXPLORE else 1), deadline=None, derandomize=not EXPLORE,
                    database=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


# ------------------------------------------------------------------ running a command
@dataclasses.dataclass
class Outcome:
    argv: list
    rc: int
    out: str
    err: str


def _snapshot(root: Path) -> dict:
    """Every entry under ``root``: (kind, link target or content hash, mtime) without following links."""
    snap = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            st_ = p.lstat()
            if stat.S_ISLNK(st_.st_mode):
                snap[p] = ("link", os.readlink(p), st_.st_mtime_ns)
            elif stat.S_ISREG(st_.st_mode):
                snap[p] = ("file", hashlib.sha256(p.read_bytes()).hexdigest(), st_.st_mtime_ns, st_.st_mode)
            else:
                snap[p] = ("dir", stat.S_IMODE(st_.st_mode))
    return snap


def invoke(argv: list, root: Path, may_change: tuple = ()) -> Outcome:
    """Run ``vdock argv`` in ``root`` and check the property; ``may_change``: files it may rewrite."""
    before = _snapshot(root)
    out, err = io.StringIO(), io.StringIO()
    cwd = os.getcwd()
    os.chdir(root)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                rc = main([str(a) for a in argv])
            except SystemExit as exc:  # argparse
                rc = exc.code
    except Exception as exc:  # noqa: BLE001 - the property: nothing escapes
        pytest.fail(f"vdock {' '.join(map(str, argv))}: traceback {exc.__class__.__name__}: {exc}")
    finally:
        os.chdir(cwd)
    o = Outcome(argv, rc, out.getvalue(), err.getvalue())
    what = f"vdock {' '.join(map(str, argv))} -> {rc}\nstdout: {o.out[-500:]}\nstderr: {o.err[-800:]}"
    allowed = DOCUMENTED | ({1} if argv[0] == "replay" else set())
    assert rc in allowed, what
    assert "Traceback" not in o.err, what
    if rc in (2, 3):
        # notes about what was done instead (a warning, an image skipped, an emulated device) are not refusals
        lines = [ln for ln in o.err.splitlines() if ln.strip() and not any(
            w in ln for w in ("warning", "skipped", "hil:"))]
        paths = sum(1 for a in argv[1:] if not str(a).startswith("-")) if argv[0] == "detect" else 1
        assert len(lines) <= paths, what  # detect: one line per bad image
    if "--json" in argv and rc == 0:
        for ln in o.out.splitlines():
            json.loads(ln, parse_constant=lambda c: pytest.fail(f"{c} in JSON: {what}"))
    after = _snapshot(root)
    changed = [p for p, v in before.items() if after.get(p) != v and p.name not in may_change
               and not (v[0] == "dir" and p in after)]  # a folder's own entry may gain files
    assert not changed, f"{what}\nchanged: {changed}"
    return o


# ------------------------------------------------------------------ values users type
NASTY_TEXT = ["nan", "NaN", "inf", "-inf", "1e308", "-1e308", "1e-320", "-5", "0", "-0", "1e3", "abc", "",
              "0x10", "1,2", " 3", "999999999999999999999"]
number_text = st.one_of(st.sampled_from(NASTY_TEXT), st.floats(allow_nan=True, allow_infinity=True).map(repr),
                        st.integers(-10**6, 10**6).map(str))
yaml_number = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**12, 10**12),
                        st.sampled_from([0, -1, 1, 0.5, 1e308, -1e308, 1e-9, 10**30]))
yaml_any = st.one_of(yaml_number, st.none(), st.booleans(), st.sampled_from(["", "x", "sim", "1e3", "yes", "~"]),
                     st.lists(yaml_number, max_size=6), st.just({}))


def _yaml_scalar(v) -> str:
    """A value as YAML 1.2 flow text (JSON, except non-finite floats)."""
    if isinstance(v, float):
        if math.isnan(v):
            return ".nan"
        if math.isinf(v):
            return ".inf" if v > 0 else "-.inf"
        return repr(v)
    if isinstance(v, list):
        return "[" + ", ".join(_yaml_scalar(x) for x in v) + "]"
    return json.dumps(v)


def _leaf_keys(cls=config_mod.Config, prefix="") -> list:
    """Every leaf of the schema as (dotted key, default value)."""
    out = []
    hints = typing.get_type_hints(cls)
    default = cls()
    for f in dataclasses.fields(cls):
        key = f"{prefix}{f.name}"
        value = getattr(default, f.name)
        if dataclasses.is_dataclass(value):
            out.extend(_leaf_keys(type(value), key + "."))
        else:
            out.append((key, value, hints[f.name]))
    return out


LEAVES = _leaf_keys()
# where a bad value used to crash or hang: drawn half the time
HOT = ("camera.", "benchmark.vertex", "benchmark.panel", "sim.dt_s", "sim.substeps", "sim.park_line",
       "sim.entrance", "decision.l_set", "decision.r_g", "runtime.rate_hz", "detector.downsample")
HOT_LEAVES = [leaf for leaf in LEAVES if leaf[0].startswith(HOT)]


@st.composite
def config_texts(draw) -> str:
    """A config: a few schema keys set to values near their default, or anything at all; or broken YAML."""
    kind = draw(st.sampled_from(["keys"] * 8 + ["broken"]))
    if kind == "broken":
        return draw(st.sampled_from(["decision: {l_set_px: [1,\n", "decision: 1\ndecision: 2\n", "- 1\n- 2\n",
                                     "nope: 1\n", "\x00\x01\x02", "camera: {width_px: 64}\ncamera: {}\n"]))
    tree: dict = {}
    leaves = st.one_of(st.sampled_from(HOT_LEAVES), st.sampled_from(LEAVES))
    for key, default, _tp in draw(st.lists(leaves, min_size=1, max_size=3, unique_by=lambda t: t[0])):
        if isinstance(default, (int, float)) and not isinstance(default, bool) and draw(st.booleans()):
            half = default // 2 if isinstance(default, int) else default / 2
            value = draw(st.sampled_from([default, default * 2, half, -default, default + 1, 0, 1]))
        elif isinstance(default, list) and draw(st.booleans()):  # the right length, nasty numbers
            value = draw(st.lists(yaml_number | st.sampled_from([0, 0.1]), min_size=len(default),
                                  max_size=len(default)))
        else:
            value = draw(yaml_any)
        *parents, leaf = key.split(".")
        node = tree
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = value
    tree.setdefault("sim", {}).setdefault("t_max_s", 20)  # bounded runs: the property, not the docking

    def emit(node, indent=0) -> str:
        text = ""
        for k, v in node.items():
            if isinstance(v, dict) and v:
                text += " " * indent + f"{k}:\n" + emit(v, indent + 2)
            else:
                text += " " * indent + f"{k}: {_yaml_scalar(v)}\n"
        return text

    return emit(tree)


@st.composite
def scenario_texts(draw) -> str:
    triple = st.lists(yaml_number, min_size=2, max_size=4)
    start = draw(st.one_of(triple, st.sampled_from([[300, -230, -90], [0, -60, 90], [0, 200, -90], [100, 5, 90]])))
    text = f"start: {_yaml_scalar(start)}\n"
    events = draw(st.lists(st.fixed_dictionaries({"t_s": yaml_number}, optional={
        "rotate_deg": yaml_number, "drag_to": triple, "freeze_camera_s": yaml_number,
        "fault": st.just("servo overload")}), max_size=3))
    if events:
        text += "events:\n" + "".join("  - {" + ", ".join(f"{k}: {_yaml_scalar(v)}" for k, v in e.items()) + "}\n"
                                      for e in events)
    if draw(st.booleans()):
        text += draw(st.sampled_from(["servo_deg: .nan\n", "name: x\n", "bogus: 1\n", "start: [1, 2, 3]\n"]))
    return text


def _tmp() -> Path:
    return Path(tempfile.mkdtemp(prefix="vdock-prop-"))


@pytest.fixture(scope="module")
def assets(tmp_path_factory):
    """Valid inputs of each kind, made once: config, scenario, images, a video, a recording (MCAP, and
    the same as the folder of earlier versions, which replay still reads)."""
    from clitools import folder_recording
    import cv2

    from vdock.config import Config
    from vdock.sim.renderer import Renderer
    from vdock.sim.rendered_source import VideoOut

    d = tmp_path_factory.mktemp("assets")
    (d / "config.yaml").write_text("decision: {l_set_px: 86}\nsim: {t_max_s: 20}\n")
    (d / "scenario.yaml").write_text("start: [0, -60, 90]\n")
    r = Renderer(Config())
    img = r.render(0.0, -60.0, math.radians(90.0), 0.0)
    cv2.imwrite(str(d / "image.png"), img)
    cv2.imwrite(str(d / "image.jpg"), img)
    video = VideoOut(d / "video.avi", (640, 480), 30)
    for k in range(8):
        video.write(r.render(0.0, -60.0 + k, math.radians(90.0), 0.0))
    video.close()
    (d / "near.yaml").write_text("start: [5, -70, 92]\n")
    (d / "short.yaml").write_text("sim: {t_max_s: 1.5}\n")  # 16 cycles: enough to replay, cheap to replay
    assert main(["sim", "--scenario", str(d / "near.yaml"), "--config", str(d / "short.yaml"), "--out", str(d / "o"),
                 "--record", str(d / "rec.mcap"), "--no-plots"]) == 12  # timeout: the recording is what counts
    shutil.rmtree(d / "o")
    folder_recording(d / "rec.mcap", d / "rec")
    return d


# ------------------------------------------------------------------ families
# the regressions of issue 12, always tried first
@_settings(30)
@given(text=config_texts(), marker=st.integers(0, 5))
@example(text="benchmark: {vertex_l_cm: [0, 0]}\n", marker=0)
@example(text="camera: {width_px: 1, height_px: 1}\n", marker=1)
@example(text="camera: {width_px: 40000, height_px: 30000}\n", marker=1)
@example(text="sim: {dt_s: 0.000001}\n", marker=1)
@example(text="camera: {calibration_file: /dev/null}\n", marker=1)
@example(text="decision: {l_set_px: 1e3}\ndecision: {c1_px: 2}\n", marker=1)
def test_random_configs(text, marker):
    root = _tmp()
    try:
        (root / "c.yaml").write_text(text)
        invoke(["config", "show", "--config", "c.yaml"], root)
        invoke(["view", "--pose=0,-60,90", "--json", "--config", "c.yaml"], root)
        invoke(["--config", "c.yaml", "sim", "--camera", "analytic", "--no-plots", "--out", "s"], root)
        invoke(["undock", "--config", "c.yaml", "--out", "u"], root)
        if marker == 0:  # drawing the marker costs a second: one example in six
            invoke(["marker", "--out", "m.svg", "--config", "c.yaml"], root)
    finally:
        shutil.rmtree(root)


@_settings(30)
@given(text=scenario_texts())
@example(text="start: [.nan, -200, 90]\n")
@example(text="start: [100, -200, 90]\nevents:\n  - {t_s: 3, rotate_deg: .inf}\n")
@example(text="start: [100, -200, 90]\nevents:\n  - {t_s: .nan, drag_to: [0, -100, 90]}\n")
@example(text="start: [0, 200, -90]\n")
def test_random_scenarios(text):
    root = _tmp()
    try:
        (root / "s.yaml").write_text(text)
        (root / "c.yaml").write_text("sim: {t_max_s: 20}\n")
        invoke(["sim", "--camera", "analytic", "--no-plots", "--scenario", "s.yaml", "--config", "c.yaml",
                "--out", "s"], root)
        invoke(["run", "--backend", "sim", "--fast", "--scenario", "s.yaml", "--max-time", "0.3", "--out", "r"], root)
    finally:
        shutil.rmtree(root)


NUMERIC_FLAGS = [
    (["view", "--pose=0,-60,90", "--json", "--servo"], None),
    (["view", "--json", "--pose"], "triple"),
    (["sim", "--camera", "analytic", "--no-plots", "--out", "s", "--start"], "triple"),
    (["undock", "--out", "u", "--start"], "triple"),
    (["run", "--out", "r", "--max-time"], None),  # the default hardware backend: no devices here, exit 3
    (["replay", "REC", "--tolerance"], None),
]
EVAL_FLAGS = ["--runs", "--jobs", "--seed", "--noise-px", "--drop", "--latency", "--backlash-deg", "--servo-lag-s",
              "--slip", "--kicks", "--kick-max-deg", "--drags", "--drag-max-cm"]


@_settings(40)
@given(which=st.integers(0, len(NUMERIC_FLAGS) - 1), a=number_text, b=number_text, c=number_text)
@example(which=0, a="inf", b="0", c="0")
@example(which=0, a="nan", b="0", c="0")
@example(which=4, a="-5", b="0", c="0")
@example(which=4, a="nan", b="0", c="0")
@example(which=5, a="nan", b="0", c="0")
@example(which=2, a="0", b="200", c="-90")
def test_numbers_on_the_command_line(assets, which, a, b, c):
    root = _tmp()
    try:
        argv, kind = NUMERIC_FLAGS[which]
        if "REC" in argv:
            shutil.copy(assets / "rec.mcap", root / "rec.mcap")
            argv = [("rec.mcap" if x == "REC" else x) for x in argv]
        value = f"{a},{b},{c}" if kind == "triple" else a
        invoke([*argv[:-1], f"{argv[-1]}={value}"], root)
    finally:
        shutil.rmtree(root)


@_settings(12)
@given(flag=st.sampled_from(EVAL_FLAGS), value=number_text)
@example(flag="--seed", value="-5")
@example(flag="--kick-max-deg", value="1e308")
@example(flag="--noise-px", value="nan")
def test_eval_numbers(flag, value):
    root = _tmp()
    try:
        runs = [] if flag == "--runs" else ["--runs", "1"]
        if flag in ("--runs", "--jobs") and value.strip().isdigit() and int(value) > 2:
            value = "2"  # a valid count: keep the run short
        invoke(["eval", *runs, "--json", "--out", "e", f"{flag}={value}"], root)
    finally:
        shutil.rmtree(root)


# ------------------------------------------------------------------ file kinds
KINDS = ["valid", "missing", "folder", "empty", "truncated", "wrong type", "garbage", "read-only", "symlink",
         "dangling symlink", "symlink to a folder"]


def _make(kind: str, path: Path, valid: Path, wrong: Path, garbage: bytes) -> None:
    """Put a file of ``kind`` at ``path``, made from the valid file ``valid``."""
    if kind == "missing":
        return
    if kind == "folder":
        path.mkdir()
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "truncated":
        data = valid.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    elif kind == "wrong type":
        shutil.copy(wrong, path)
    elif kind == "garbage":
        path.write_bytes(garbage)
    elif kind in ("valid", "read-only"):
        shutil.copy(valid, path)
        if kind == "read-only":
            path.chmod(0o444)
    elif kind == "symlink":
        shutil.copy(valid, path.with_name("target" + valid.suffix))
        path.symlink_to(path.with_name("target" + valid.suffix))
    elif kind == "dangling symlink":
        path.symlink_to(path.with_name("nowhere" + valid.suffix))
    elif kind == "symlink to a folder":
        path.with_name("somefolder").mkdir()
        path.symlink_to(path.with_name("somefolder"))


# slot: (asset it stands for, an asset of the wrong type, the command with F for the file)
FILE_SLOTS = [
    ("config.yaml", "image.png", ["config", "show", "--config", "F"]),
    ("config.yaml", "video.avi", ["view", "--pose=0,-60,90", "--config", "F"]),
    ("scenario.yaml", "image.jpg", ["sim", "--camera", "analytic", "--no-plots", "--scenario", "F", "--out", "s"]),
    ("image.png", "config.yaml", ["detect", "F"]),
    ("image.jpg", "video.avi", ["detect", "F", "--annotate", "ann"]),
    ("video.avi", "image.jpg", ["video", "F"]),
    ("rec/cycles.csv", "image.png", ["replay", "rec"]),
    ("rec/frames.mkv", "config.yaml", ["replay", "rec"]),
    ("rec/config.yaml", "video.avi", ["replay", "rec"]),
    ("rec.mcap", "image.png", ["replay", "F"]),
    ("image.png", "scenario.yaml", ["calibrate", "colours", "--images", "imgs", "--frames", "3"]),
]


@_settings(40)
@given(slot=st.integers(0, len(FILE_SLOTS) - 1), kind=st.sampled_from(KINDS),
       garbage=st.binary(min_size=1, max_size=64))
def test_file_kinds(assets, slot, kind, garbage):
    asset, wrong, argv = FILE_SLOTS[slot]
    root = _tmp()
    try:
        if asset.startswith("rec/"):
            shutil.copytree(assets / "rec", root / "rec")
            (root / asset).unlink()
            target = root / asset
        elif argv[:2] == ["calibrate", "colours"]:
            (root / "imgs").mkdir()
            target = root / "imgs" / Path(asset).name
        else:
            target = root / ("in" + Path(asset).suffix)
        _make(kind, target, assets / asset, assets / wrong, garbage)
        invoke([str(target.relative_to(root)) if a == "F" else a for a in argv], root)
    finally:
        for p in root.rglob("*"):  # read-only files and folders must go too
            if not p.is_symlink():
                p.chmod(0o755)
        shutil.rmtree(root)


# ------------------------------------------------------------------ outputs that exist (part A)
@pytest.mark.parametrize("argv", [
    ["sim", "--camera", "analytic", "--no-plots", "--out", "old"],
    ["view", "--pose=0,-60,90", "--render", "old/old.png"],
    ["marker", "--out", "old/old.svg"],
    ["video", "VIDEO", "--csv", "old/old.csv"],
    ["sim", "--no-plots", "--out", "s", "--record", "old/old.mcap"],
], ids=["sim --out", "view --render", "marker --out", "video --csv", "sim --record"])
def test_existing_outputs_are_kept_without_force(assets, argv):
    root = _tmp()
    try:
        (root / "old").mkdir()
        for name in ("log.csv", "summary.json", "old.png", "old.svg", "old.csv", "old.mcap"):
            (root / "old" / name).write_text("a user's file\n")
        argv = [str(assets / "video.avi") if a == "VIDEO" else a for a in argv]
        o = invoke(argv, root)
        assert o.rc == 2 and "--force" in o.err, o
    finally:
        shutil.rmtree(root)

"""MCAP recordings read back with the ``mcap`` reader, and the live Foxglove WebSocket view
of a running ``vdock sim`` watched by a ``websockets`` client."""

import json
import os
import re
import select
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from clitools import cli_here
from mcap.reader import make_reader
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoders
from mcap_ros2.decoder import DecoderFactory as Ros2Decoders

from vdock.cli import main
from vdock.runlog import read_rows

PER_CYCLE = {"/camera/image": "foxglove.RawImage", "/camera/calibration": "foxglove.CameraCalibration",
             "/vision/annotations": "foxglove.ImageAnnotations", "/vision/features": "vdock.Features",
             "/control/state": "vdock.State", "/control/commands": "vdock.Commands", "/robot/servo": "vdock.Servo",
             "/robot/base": "vdock.Base", "/vdock/loop": "vdock.Loop", "/sim/truth": "vdock.TruePose",
             "/sim/scene": "foxglove.SceneUpdate"}
ROS2 = {"/camera/image": "sensor_msgs/msg/Image", "/camera/calibration": "sensor_msgs/msg/CameraInfo",
        "/cmd_vel": "geometry_msgs/msg/Twist"}


def _near(tmp_path, start="10, -110, 95"):
    sc = tmp_path / "near.yaml"
    sc.write_text(f"start: [{start}]\n")
    return sc


def _vdock(*args, **kw):
    return subprocess.run([sys.executable, "-m", "vdock.cli", *args], capture_output=True, text=True, **kw)


@pytest.fixture(scope="module")
def recording(tmp_path_factory, near_docking):
    """One rendered docking recorded (foxglove schemas: the shared one, conftest.near_docking) and once
    more with ROS 2 schemas."""
    d = tmp_path_factory.mktemp("rec")
    rec = d / "ros2.mcap"
    assert main(["sim", "--scenario", str(_near(d)), "--out", str(d / "ros2"), "--record", str(rec), "--no-plots",
                 "--ros2"]) == 0
    return {"fox": near_docking["mcap"], "ros2": rec, "log": read_rows(near_docking["log"])}


def _summary(path):
    with open(path, "rb") as fh:
        r = make_reader(fh)
        s = r.get_summary()
        return r.get_header(), s, {ch.topic: (ch, s.schemas[ch.schema_id]) for ch in s.channels.values()}


def test_recording_channels_schemas_counts_and_times(recording):
    header, s, chans = _summary(recording["fox"])
    cycles = len(recording["log"])
    assert cycles > 100
    for topic, schema in PER_CYCLE.items():
        ch, sch = chans[topic]
        assert sch.name == schema, topic
        assert s.statistics.channel_message_counts[ch.id] == cycles, topic
    assert chans["/camera/image"][0].message_encoding == "protobuf"
    assert chans["/control/state"][0].message_encoding == "json" and chans["/control/state"][1].encoding == "jsonschema"
    assert chans["/vdock/log"][1].name == "foxglove.Log"
    assert s.statistics.channel_message_counts[chans["/vdock/log"][0].id] >= 5  # the state transitions
    times: dict = {}
    last = 0
    with open(recording["fox"], "rb") as fh:
        for _, ch, msg in make_reader(fh).iter_messages(log_time_order=False):
            assert msg.log_time >= last  # written in time order
            last = msg.log_time
            times.setdefault(ch.topic, []).append(msg.log_time)
    for topic in PER_CYCLE:
        assert np.all(np.diff(times[topic]) > 0), topic  # one message per cycle, strictly later
    assert times["/camera/image"] == times["/control/state"]  # a cycle's messages share its time


def test_recording_states_follow_the_log(recording):
    log = recording["log"]
    states, feats = [], []
    with open(recording["fox"], "rb") as fh:
        for _, ch, msg in make_reader(fh).iter_messages(topics=["/control/state", "/vision/features"]):
            (states if ch.topic == "/control/state" else feats).append(json.loads(msg.data))
    assert [s["state"] for s in states] == [r["state"] for r in log]
    assert [s["cycle"] for s in states] == list(range(len(log)))
    assert states[-1]["state"] == "Docked" and states[0]["c1"] is not None
    assert [f["tracked"]["u_B"] for f in feats] == pytest.approx([r["u_B"] for r in log], abs=1e-3)
    assert all(f["l_set_px"] == 86.0 for f in feats)


class FrameKeeper:
    """A sink keeping a copy of every frame it is handed."""

    def __init__(self):
        self.frames = []

    def cycle(self, c):
        self.frames.append(c.frame.copy())

    def close(self, complete=None):
        pass


def test_a_frame_decodes_to_the_recorded_pixels(cfg, tmp_path):
    from vdock.sim.rendered_source import RenderedSource
    from vdock.sim.scenario import Scenario
    from vdock.sim.runner import simulate
    from vdock.telemetry import Sinks, open_sinks

    cfg.sim.t_max_s = 3.0
    rec, keeper = tmp_path / "r.mcap", FrameKeeper()
    sink = Sinks([open_sinks(cfg, record=str(rec)), keeper])
    src = RenderedSource(cfg)
    simulate(cfg, Scenario("t", (30.0, -150.0, 100.0)), src, "rendered", sink=sink)
    sink.close()
    with open(rec, "rb") as fh:
        images = [m for *_, m in make_reader(fh, decoder_factories=[ProtobufDecoders()])
                  .iter_decoded_messages(topics=["/camera/image"])]
    assert len(images) == len(keeper.frames) == 31
    for k in (0, 17, 30):
        img = images[k]
        assert (img.width, img.height, img.encoding, img.step) == (640, 480, "bgr8", 1920)
        pixels = np.frombuffer(img.data, np.uint8).reshape(480, 640, 3)
        assert pixels.std() > 10 and np.array_equal(pixels, keeper.frames[k])
    assert not np.array_equal(keeper.frames[0], keeper.frames[30])


def test_ros2_recording(recording):
    header, s, chans = _summary(recording["ros2"])
    assert header.profile == "ros2"
    for topic, name in ROS2.items():
        ch, sch = chans[topic]
        assert sch.name == name and sch.encoding == "ros2msg" and ch.message_encoding == "cdr"
        assert s.statistics.channel_message_counts[ch.id] == len(recording["log"])
    got = {}
    with open(recording["ros2"], "rb") as fh:
        reader = make_reader(fh, decoder_factories=[Ros2Decoders()])
        for _, ch, msg, m in reader.iter_decoded_messages(topics=list(ROS2)):
            got.setdefault(ch.topic, []).append(m)
    img, info, tw = got["/camera/image"][0], got["/camera/calibration"][0], got["/cmd_vel"][10]
    assert (img.width, img.height, img.encoding, len(img.data)) == (640, 480, "bgr8", 640 * 480 * 3)
    assert info.k[0] == pytest.approx(692.8) and info.distortion_model == "plumb_bob"
    row = recording["log"][10]
    assert abs(row["v_cmd_cm_s"]) > 1 and tw.linear.x == pytest.approx(row["v_cmd_cm_s"] / 100, rel=1e-5)
    assert tw.angular.z == pytest.approx(row["w_cmd_rad_s"], rel=1e-5, abs=1e-9)
    r = _vdock("replay", str(recording["ros2"]))
    assert r.returncode == 0 and "no differences" in r.stdout, r.stdout + r.stderr


def _bad(tmp_path, good: Path):
    data = good.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    junk = tmp_path / "junk.mcap"
    junk.write_text("not an mcap at all\n")
    # a real MCAP without the camera: the state channel only
    from mcap.writer import Writer
    partial = tmp_path / "nocam.mcap"
    with open(partial, "wb") as fh:
        w = Writer(fh)
        w.start()
        sid = w.register_schema("vdock.State", "jsonschema", b"{}")
        cid = w.register_channel("/control/state", "json", sid)
        w.add_message(cid, 1, b'{"state": "Blind"}', 1)
        w.finish()
    return {cut: "truncated", junk: "not an MCAP file", partial: "no /camera/image channel",
            tmp_path / "missing.mcap": "no such file"}


def test_bad_recordings_one_line_exit_2(recording, tmp_path):
    for path, needle in _bad(tmp_path, recording["fox"]).items():
        # a missing file is refused before anything is read: in-process; the damaged files in real processes
        r = _vdock("replay", str(path)) if path.exists() else cli_here("replay", path)
        assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr, (path, r.stderr)
        assert r.stderr.count("\n") == 1, r.stderr


def test_record_output_is_refused_unless_forced(tmp_path):
    rec = tmp_path / "r.mcap"
    rec.write_bytes(b"precious")
    args = ["sim", "--camera", "rendered", "--start=0,-60,90", "--out", str(tmp_path / "o"), "--no-plots"]
    r = cli_here(*args, "--record", str(rec))  # in-process, as the recording run below
    assert r.returncode == 2 and "exists" in r.stderr and "--force" in r.stderr and r.stderr.count("\n") == 1
    assert rec.read_bytes() == b"precious"
    r = cli_here(*args, "--record", str(tmp_path / "folder"))
    assert r.returncode == 2 and ".mcap" in r.stderr
    os.chmod(rec, 0o640)
    link = tmp_path / "link.mcap"
    link.symlink_to(rec)
    assert main([*args, "--record", str(link), "--force"]) == 0
    assert link.is_symlink() and rec.read_bytes()[:8] == b"\x89MCAP0\r\n" and (rec.stat().st_mode & 0o777) == 0o640
    assert not list(tmp_path.glob("*.partial")) and not list(tmp_path.glob(".*.partial"))
    args2 = [a if a != str(tmp_path / "o") else str(tmp_path / "o2") for a in args]
    r = cli_here(*args2, "--record", str(tmp_path / "never.mcap"), "--video", str(tmp_path / "v.xyz"))
    assert r.returncode == 2 and "--video" in r.stderr  # failed before the first cycle: no recording left
    assert not (tmp_path / "never.mcap").exists() and not list(tmp_path.glob("*.partial"))


def test_folder_recordings_still_replay(recording, near_folder, tmp_path):
    """An old recording folder (FFV1 frames + cycles.csv) made from the MCAP's frames and rows replays
    with no differences.  The FFV1 frames and config.yaml are the shared folder's (conftest.near_folder,
    made from this MCAP by clitools.folder_recording); the cycles.csv here has the rows' own columns."""
    import shutil

    from vdock.runlog import CsvLog
    from vdock.telemetry.mcap_read import McapRecording

    d = tmp_path / "old"
    d.mkdir()
    for name in ("config.yaml", "frames.mkv"):
        shutil.copyfile(near_folder / name, d / name)
    rec = McapRecording(recording["fox"])
    rows = [row for _, row in rec.frames()]
    rec.close()
    with CsvLog(d / "cycles.csv", list(rows[0]), digits=17) as log:  # as the folder format wrote it
        for row in rows:
            log.write(row)
    r = _vdock("replay", str(d))
    assert r.returncode == 0 and f"{len(rows)} cycles replayed: no differences" in r.stdout, r.stdout + r.stderr


# ------------------------------------------------------------------ live
def _connect(port: int, timeout_s: float = 20.0):
    """A ``websockets`` connection offering only foxglove.websocket.v1 (retried while the server starts)."""
    from websockets.sync.client import connect

    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.websocket.v1"], open_timeout=2)
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)


class FoxgloveClient:
    """The client side of foxglove.websocket.v1, enough to subscribe and read messages."""

    def __init__(self, ws):
        self.ws = ws
        self.channels: dict[int, dict] = {}

    def wait_for_topics(self, topics, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while not set(topics) <= {c["topic"] for c in self.channels.values()}:
            msg = self.ws.recv(timeout=max(0.01, deadline - time.monotonic()))
            if isinstance(msg, str):
                op = json.loads(msg)
                if op["op"] == "advertise":
                    self.channels.update({c["id"]: c for c in op["channels"]})

    def subscribe(self, topics) -> dict[int, dict]:
        subs = {}
        for k, (cid, ch) in enumerate(c for c in self.channels.items() if c[1]["topic"] in topics):
            subs[k + 1] = ch
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": s, "channelId": ch["id"]}
                                                                       for s, ch in subs.items()]}))
        return subs

    def next_message(self, timeout_s: float):
        """(subscription id, timestamp ns, payload) of the next binary message."""
        deadline = time.monotonic() + timeout_s
        while True:
            msg = self.ws.recv(timeout=max(0.01, deadline - time.monotonic()))
            if isinstance(msg, bytes) and msg[0] == 0x01:
                sub, ts = struct.unpack_from("<IQ", msg, 1)
                return sub, ts, msg[13:]


def _live_port(proc) -> int:
    deadline = time.monotonic() + 60
    buf = ""
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stderr], [], [], 1.0)
        if ready:
            line = proc.stderr.readline()
            assert line, "vdock sim ended before serving"
            buf += line
            m = re.search(r"ws://127\.0\.0\.1:(\d+)", line)
            if m:
                return int(m.group(1))
    raise AssertionError(f"no live address printed: {buf}")


def test_live_sim_serves_image_and_state_and_changes_nothing(tmp_path):
    sc = _near(tmp_path, "0, -80, 90")
    plain, live = tmp_path / "plain", tmp_path / "live"
    assert main(["sim", "--scenario", str(sc), "--out", str(plain), "--no-plots"]) == 0
    proc = subprocess.Popen([sys.executable, "-m", "vdock.cli", "sim", "--scenario", str(sc), "--out", str(live),
                             "--no-plots", "--live", "127.0.0.1:0", "--live-speed", "4"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        ws = _connect(_live_port(proc)).__enter__()
        assert ws.subprotocol == "foxglove.websocket.v1"
        client = FoxgloveClient(ws)
        client.wait_for_topics(["/camera/image", "/control/state"], timeout_s=10)
        chans = {c["topic"]: c for c in client.channels.values()}
        assert chans["/camera/image"]["schemaName"] == "foxglove.RawImage"
        assert chans["/control/state"]["encoding"] == "json"
        subs = client.subscribe(["/camera/image", "/control/state"])
        t0 = time.monotonic()
        got = {}
        while len(got) < 2:
            sub, ts, payload = client.next_message(timeout_s=1.0 - (time.monotonic() - t0))
            got.setdefault(subs[sub]["topic"], payload)
        assert time.monotonic() - t0 < 1.0
        state = json.loads(got["/control/state"])
        assert state["state"] in {"Blind", "Aiming", "Adistance", "Atangent", "Around", "Gate", "Parking", "Docked"}
        ch = chans["/camera/image"]
        import base64
        schema = Schema(id=1, name=ch["schemaName"], encoding=ch["schemaEncoding"], data=base64.b64decode(ch["schema"]))
        img = ProtobufDecoders().decoder_for("protobuf", schema)(got["/camera/image"])
        assert (img.width, img.height, img.encoding, len(img.data)) == (640, 480, "bgr8", 640 * 480 * 3)
        ws.__exit__(None, None, None)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert (live / "log.csv").read_text() == (plain / "log.csv").read_text()
    a, b = (json.loads((d / "summary.json").read_text()) for d in (plain, live))
    assert a == b and a["docked"]


def test_live_port_in_use_is_one_line_exit_2(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        rec = tmp_path / "r.mcap"
        r = _vdock("sim", "--camera", "rendered", "--out", str(tmp_path / "o"), "--live", f"127.0.0.1:{port}",
                   "--record", str(rec))
    assert r.returncode == 2 and "in use" in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert not rec.exists() and not list(tmp_path.glob("*.partial")) and not list(tmp_path.glob(".*.partial"))
    r = cli_here("sim", "--out", tmp_path / "o", "--live", "nohost:")  # refused as it is read: in-process
    assert r.returncode == 2 and "[HOST:]PORT" in r.stderr and r.stderr.count("\n") == 1


def test_runtime_fault_cycles_are_logged_and_the_recording_replays(cfg, tmp_path):
    """A servo fault in the real-time loop: its cycles are recorded (state, zero command, the fault
    as a Log message) without frames, and replay skips them and still finds no difference."""
    from vdock.runtime import RuntimeLoop, SteppedClock
    from vdock.sim.scenario import Scenario
    from vdock.sim.world import SimBaseDevice, SimCamera, SimServoDevice, World
    from vdock.telemetry import open_sinks

    world = World(cfg, Scenario("t", (0.0, -120.0, 90.0)))
    servo = SimServoDevice(world)

    def tick(dt):
        world.advance(dt)
        servo.fail = "injected servo timeout" if 2.0 <= world.t < 2.5 else None

    rec = tmp_path / "run.mcap"
    loop = RuntimeLoop(cfg, SimCamera(world), servo, SimBaseDevice(world), SteppedClock(), tmp_path / "log.csv", tick,
                       sink=open_sinks(cfg, record=str(rec)))
    rep = loop.run(max_time_s=120)
    assert rep.docked and len(rep.faults) == 1 and "injected servo timeout" in rep.faults[0][1]
    with open(rec, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[ProtobufDecoders()])
        loops = [json.loads(msg.data) for *_, msg in reader.iter_messages(topics=["/vdock/loop"])]
        logs = [m for *_, m in reader.iter_decoded_messages(topics=["/vdock/log"])]
    _, s, chans = _summary(rec)
    images = s.statistics.channel_message_counts[chans["/camera/image"][0].id]
    rows = read_rows(tmp_path / "log.csv")  # one row per cycle (RunReport.cycles leaves out the last)
    assert len(loops) == len(rows) and [x["t_s"] for x in loops] == pytest.approx([r["t_s"] for r in rows])
    held = [x for x in loops if not x["processed"]]
    assert len(held) == sum(1 for r in rows if r["fault"]) >= 5 and images == len(rows) - len(held)
    assert sum(x["reset"] for x in loops) == 1  # the tracker restarted once, on resuming
    faults = [m.message for m in logs if m.message.startswith("fault: ")]
    assert len(faults) == 1 and "injected servo timeout" in faults[0]
    assert [m.message for m in logs if m.message == "resumed"] == ["resumed"]
    r = _vdock("replay", str(rec))
    assert r.returncode == 0 and f"{images} cycles replayed: no differences" in r.stdout, r.stdout + r.stderr


def test_a_failed_servo_command_mid_cycle_replays_without_a_difference(cfg, tmp_path):
    """A servo that fails the cycle's command (not its read): the base is stopped and the status
    says zero, but the cycle's recorded command is still the plan, which the replay compares with
    its own (a review found 1 difference, "v_cmd_cm_s 0 -> 5", while that command was the zero sent)."""
    from vdock.drivers.interfaces import DeviceError
    from vdock.runtime import RuntimeLoop, SteppedClock
    from vdock.sim.scenario import Scenario
    from vdock.sim.world import SimBaseDevice, SimCamera, SimServoDevice, World
    from vdock.telemetry import open_sinks

    world = World(cfg, Scenario("t", (0.0, -120.0, 90.0)))
    servo = SimServoDevice(world)
    set_angle, failed = servo.set_angle_deg, []

    def fail_once(deg):
        if world.t >= 2.0 and not failed:
            failed.append(world.t)
            raise DeviceError("servo sim", "injected command failure")
        return set_angle(deg)

    servo.set_angle_deg = fail_once
    rec = tmp_path / "run.mcap"
    loop = RuntimeLoop(cfg, SimCamera(world), servo, SimBaseDevice(world), SteppedClock(), tmp_path / "log.csv",
                       world.advance, sink=open_sinks(cfg, record=str(rec)))
    rep = loop.run(max_time_s=120)
    assert failed and rep.docked and len(rep.faults) == 1 and "injected command failure" in rep.faults[0][1]
    r = _vdock("replay", str(rec))
    assert r.returncode == 0 and "cycles replayed: no differences" in r.stdout, r.stdout + r.stderr


class SlowSink:
    """A sink that takes 20 ms per cycle, like a slow disk."""

    def __init__(self):
        self.seen = []

    def cycle(self, c):
        time.sleep(0.02)
        self.seen.append(c.index)

    def close(self, complete=None):
        pass


def test_background_telemetry_never_blocks_the_realtime_loop(capsys):
    from vdock.telemetry import Cycle
    from vdock.telemetry.background import Background

    slow = SlowSink()
    bg = Background(slow, drop_when_full=True, max_queued=2)
    t = time.perf_counter()
    for k in range(20):
        bg.cycle(Cycle(k, 0.1 * k, 0.1, "Blind"))
    assert time.perf_counter() - t < 0.02  # never waited for the sink
    bg.close()
    assert bg.dropped > 10 and len(slow.seen) == 20 - bg.dropped and slow.seen == sorted(slow.seen)
    assert f"{bg.dropped} cycles were not recorded" in capsys.readouterr().err
    slow = SlowSink()
    bg = Background(slow, drop_when_full=False, max_queued=2)  # the sim: waits, loses nothing
    for k in range(10):
        bg.cycle(Cycle(k, 0.1 * k, 0.1, "Blind"))
    bg.close()
    assert slow.seen == list(range(10)) and bg.dropped == 0


def test_the_shipped_layout_names_recorded_channels_and_fields(recording):
    """Every topic and message path of docs/foxglove_layout.json exists in a recording."""
    layout = json.loads((Path(__file__).parents[1] / "docs" / "foxglove_layout.json").read_text())
    _, s, chans = _summary(recording["fox"])
    panels = layout["configById"]

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(panels)
    topics = [panels["Image!camera"]["imageMode"]["imageTopic"], panels["Image!camera"]["imageMode"]["calibrationTopic"],
              *panels["Image!camera"]["imageMode"]["annotations"], *panels["3D!scene"]["topics"],
              panels["RosOut!log"]["topicToRender"]]
    for name, cfg in panels.items():
        for p in cfg.get("paths", []):
            topic, _, field = p["value"].partition(".")
            topics.append(topic)
            props = json.loads(chans[topic][1].data)["properties"]
            for part in field.split("."):
                assert part in props, p["value"]
                props = props[part].get("properties", {})
    assert all(t in chans for t in topics), set(topics) - set(chans)


class FailingSink:
    """A sink whose disk is full."""

    def cycle(self, c):
        raise OSError(28, "No space left on device")

    def close(self, complete=None):
        pass


def test_a_full_disk_ends_telemetry_with_one_line():
    from vdock.errors import InputError
    from vdock.telemetry import Cycle
    from vdock.telemetry.background import Background

    bg = Background(FailingSink())
    for k in range(3):
        bg.cycle(Cycle(k, 0.1 * k, 0.1, "Blind"))
    with pytest.raises(InputError, match="No space left on device"):
        bg.close()


def test_live_addresses():
    from vdock.errors import InputError
    from vdock.telemetry.live import is_loopback, parse_address

    assert parse_address("8765") == ("127.0.0.1", 8765)
    assert parse_address("0.0.0.0:9000") == ("0.0.0.0", 9000)
    assert parse_address("[::1]:8765") == ("::1", 8765)
    for bad in ("", "x", "1:2:", "99999", ":80", "-1"):
        with pytest.raises(InputError, match=r"\[HOST:\]PORT"):
            parse_address(bad)
    assert is_loopback("127.0.0.1") and is_loopback("127.1.2.3") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.5") and not is_loopback("robot.local")

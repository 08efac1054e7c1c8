"""`vdock serve`: the control API over real HTTP on loopback, driving the simulated robot."""

import asyncio
import gc
import json
import os
import re
import signal
import socket
import subprocess
import sys
import time

import aiohttp
import cv2
import jsonschema
import numpy as np
import pytest
from openapi_spec_validator import validate as validate_openapi
from serve_rig import Served

from vdock.cli import main
from vdock.commands.serve_cmd import SWITCH_INTERVAL_S
from vdock.config import Config, dump_yaml
from vdock.errors import InputError
from vdock.serve.openapi import schema
from vdock.serve.security import TOKEN_ENV, parse_bind, resolve_token

TOKEN = "a-test-token-of-32-characters-xx"


def _status_validator():
    doc = schema()
    return jsonschema.Draft202012Validator({"$ref": "#/components/schemas/Status", **doc})


def _zero_within(served, t_asked: float, limit_s: float = 1.0):
    """Seconds from ``t_asked`` until the world's command is zero (None if not within ``limit_s``)."""
    while time.monotonic() - t_asked < limit_s:
        if served.world.cmd_v == 0.0 and served.world.cmd_w == 0.0:
            return time.monotonic() - t_asked
        time.sleep(0.0005)
    return None


def _stays_zero(served, seconds: float) -> bool:
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        if served.world.cmd_v != 0.0 or served.world.cmd_w != 0.0:
            return False
        time.sleep(0.002)
    return True


@pytest.fixture
def served():
    with Served() as s:
        yield s


def test_dock_to_docked_then_undock_with_409s(served):
    validator = _status_validator()
    code, body, _ = served.call("GET", "/api/status")
    assert code == 200 and body["state"] == "Idle" and body["docked"] is False
    validator.validate(body)
    assert served.call("POST", "/api/undock")[:2] == (409, {"error": "not docked"})
    assert served.call("POST", "/api/cancel")[0] == 409
    code, body, _ = served.call("POST", "/api/dock", {"client": "test"})
    assert (code, body) == (202, {"accepted": "dock"})
    code, body, _ = served.call("POST", "/api/dock")  # before the loop's next cycle, too
    assert code == 409 and "busy" in body["error"]
    assert served.call("POST", "/api/undock")[0] == 409
    st = served.wait_for(lambda st: st["state"] == "Adistance", 30)
    validator.validate(st)
    assert st["active"] and st["mission"] == "dock" and st["command"]["v_cm_s"] > 0
    st = served.wait_for(lambda st: not st["active"], 60)
    assert st["state"] == "Docked" and st["docked"] and st["result"]["outcome"] == "docked", st["result"]
    assert [s["state"] for s in st["timeline"]][:2] == ["Aiming", "Adistance"]
    assert st["timeline"][-1]["state"] == "Docked" and served.world.cmd_v == 0.0
    validator.validate(served.call("GET", "/api/status")[1])
    assert served.call("POST", "/api/dock")[:2] == (409, {"error": "already docked"})
    assert served.call("POST", "/api/undock", {"client": "test"})[:2] == (202, {"accepted": "undock"})
    st = served.wait_for(lambda st: not st["active"], 60)
    assert st["state"] == "Undocked" and not st["docked"] and st["result"]["mission"] == "undock"
    assert served.world.robot.y_cm < -30  # backed out to about R_g


def test_cancel_and_stop_mid_approach_zero_the_base_within_200ms(served):
    assert served.call("POST", "/api/dock")[0] == 202
    served.wait_for(lambda st: st["state"] == "Adistance" and st["command"]["v_cm_s"] > 5, 30)
    assert served.world.cmd_v > 5
    t = time.monotonic()
    assert served.call("POST", "/api/cancel", {"client": "test"})[0] == 202
    dt = _zero_within(served, t)
    assert dt is not None and dt <= 0.2, dt
    assert _stays_zero(served, 0.5)
    st = served.wait_for(lambda st: not st["active"], 5)
    assert st["state"] == "Cancelled" and st["result"] == {"mission": "dock", "outcome": "cancelled", "reason": None,
                                                           "detail": "cancelled by test", "t_s": st["result"]["t_s"]}
    # again, and this time stop: the base is at zero when the answer comes
    assert served.call("POST", "/api/dock")[0] == 202
    served.wait_for(lambda st: st["state"] == "Adistance" and st["command"]["v_cm_s"] > 5, 30)
    t = time.monotonic()
    code, body, _ = served.call("POST", "/api/stop")
    answered = time.monotonic() - t
    assert (code, body) == (200, {"accepted": "stop"}) and served.world.cmd_v == 0.0 and answered <= 0.2
    assert served.call("GET", "/api/status")[1]["command"]["v_cm_s"] == 0.0
    assert _stays_zero(served, 0.5)
    st = served.wait_for(lambda st: not st["active"], 5)
    assert st["state"] == "Stopped" and st["result"]["outcome"] == "stopped"
    assert served.call("POST", "/api/stop")[0] == 200  # idle: still accepted


def test_a_stop_that_lands_mid_cycle_is_what_that_cycle_reports(served):
    """A stop asked while a cycle runs (after it took its requests, before it sent to the base):
    the base gets zero, and the status reports the zero it sent, not the command it had planned
    (which the cycle's row keeps: a replay compares plans).  (A helper session's probe found the
    race: 1 in 184 stops under load, the status said 30 cm/s until the next cycle.)  Here the
    stop is asked from the servo command, which each cycle sends just before the base's."""
    assert served.call("POST", "/api/dock")[0] == 202
    served.wait_for(lambda st: st["state"] == "Adistance" and st["command"]["v_cm_s"] > 5, 30)
    seen = {}
    set_angle, on_cycle = served.servo.set_angle_deg, served.service.loop.on_cycle

    def stop_mid_cycle(deg):
        if "asked" not in seen:
            seen["asked"] = True
            served.service.stop("test")
        return set_angle(deg)

    def record(row, frame, det):
        on_cycle(row, frame, det)
        if seen.get("asked") and "status" not in seen:
            seen["row"], seen["status"], seen["base"] = dict(row), served.service.status(), served.world.cmd_v

    served.service.loop.on_cycle = record
    served.servo.set_angle_deg = stop_mid_cycle
    t_end = time.monotonic() + 10
    while "status" not in seen and time.monotonic() < t_end:
        time.sleep(0.005)
    assert "status" in seen, "no cycle after the stop was asked"
    assert seen["base"] == 0.0 and seen["row"]["v_cmd_cm_s"] > 5  # the plan, as logged
    assert (seen["status"]["command"]["v_cm_s"], seen["status"]["command"]["w_rad_s"]) == (0.0, 0.0)
    st = served.wait_for(lambda st: not st["active"], 5)
    assert st["state"] == "Stopped" and st["result"]["detail"] == "stopped by test"


def test_503_while_a_device_is_faulted(served):
    served.base.silent = True  # base feedback stops
    st = served.wait_for(lambda st: st["fault"], 5)
    assert "feedback silent" in st["fault"] and st["last_fault"]["cause"].startswith("base")
    code, body, _ = served.call("POST", "/api/dock")
    assert code == 503 and body["error"].startswith("device fault: base: feedback silent")
    assert served.call("POST", "/api/stop")[0] == 200  # stop is never refused
    served.base.silent = False
    served.wait_for(lambda st: not st["fault"], 10)
    assert served.call("POST", "/api/dock")[0] == 202


def test_a_fault_during_docking_stops_the_base_and_the_loop_waits(served):
    served.cfg.runtime.fault_exit_s = 0.3  # loop time: the mission fails quickly
    assert served.call("POST", "/api/dock")[0] == 202
    served.wait_for(lambda st: st["state"] == "Adistance" and st["command"]["v_cm_s"] > 5, 30)
    t = time.monotonic()
    served.camera.frozen = True
    dt = _zero_within(served, t)
    assert dt is not None and dt <= 0.2, dt
    st = served.wait_for(lambda st: not st["active"], 10)
    assert st["result"]["outcome"] == "failed" and st["result"]["reason"] == "driver_fault"
    assert served.call("POST", "/api/dock")[0] == 503
    served.camera.frozen = False
    served.wait_for(lambda st: not st["fault"], 10)
    assert served.service.thread.is_alive() and served.call("POST", "/api/dock")[0] == 202


def test_a_crashed_loop_stops_the_base_and_the_api_says_so(served):
    assert served.call("POST", "/api/dock")[0] == 202
    served.wait_for(lambda st: st["state"] == "Adistance" and st["command"]["v_cm_s"] > 5, 30)

    def broken():  # a bug in a camera driver: not a DeviceError
        raise ZeroDivisionError("division by zero")

    served.camera.latest = broken
    t = time.monotonic()
    dt = _zero_within(served, t)
    assert dt is not None and dt <= 0.2, dt
    served.service.thread.join(5)
    st = served.call("GET", "/api/status")[1]
    assert not st["loop"]["alive"] and "ZeroDivisionError" in st["loop"]["crash"]
    code, body, _ = served.call("POST", "/api/dock")
    assert code == 503 and body["error"].startswith("the loop is not running: ZeroDivisionError")
    assert served.call("POST", "/api/stop")[0] == 200


@pytest.mark.parametrize("body, why", [
    (b"{not json", "not JSON"), (b"[1, 2]", "expected a JSON object"), (b'"dock"', "expected a JSON object"),
    (b'{"client": "t", "speed": 3}', "unknown key 'speed'"), (b'{"client": 42}', "body.client"),
    (b'{"client": ""}', "body.client"), (b"\xff\xfe", "not JSON"), (b'{"client": "a\\u0000b"}', "body.client"),
])
def test_malformed_body_is_one_json_error_400(served, body, why):
    for path in ("/api/dock", "/api/stop"):
        code, raw, hdrs = served.call("POST", path, body, {"Content-Type": "application/json"}, raw=True)
        answer = json.loads(raw)
        assert code == 400 and hdrs["Content-Type"].startswith("application/json")
        assert list(answer) == ["error"] and why in answer["error"], answer
    assert served.service.status()["state"] == "Idle"  # nothing started
    code, answer, _ = served.call("POST", "/api/dock", b"x" * 10000)
    assert code == 413 and list(answer) == ["error"]
    assert served.call("GET", "/api/nothing-here")[:2] == (404, {"error": "Not Found"})
    assert served.call("GET", "/api/dock")[0] == 405


def test_token_required_everywhere_when_set():
    with Served(token=TOKEN) as s:
        for path in ("/api/status", "/api/camera.mjpg", "/api/camera.jpg", "/api/status/stream",
                     "/api/openapi.json", "/static/console.js"):
            code, body, hdrs = s.call("GET", path)
            assert code == 401 and "token" in body["error"] and hdrs["WWW-Authenticate"].startswith("Bearer")
        assert s.call("POST", "/api/dock")[0] == 401 and s.call("POST", "/api/stop")[0] == 401
        code, page, hdrs = s.call("GET", "/", raw=True)
        assert code == 401 and b'id="login"' in page and "script-src 'sha256-" in hdrs["Content-Security-Policy"]
        assert s.call("GET", "/api/status", headers={"Authorization": "Bearer " + "x" * 32})[0] == 401
        code, body, _ = s.call("GET", "/api/status", headers={"Authorization": f"Bearer {TOKEN}"})
        assert code == 200 and body["state"] == "Idle"
        assert s.call("POST", "/api/session", {"token": "wrong" * 8})[0] == 401
        code, _, hdrs = s.call("POST", "/api/session", {"token": TOKEN}, raw=True)
        cookie = hdrs["Set-Cookie"]
        assert code == 204 and "HttpOnly" in cookie and "SameSite=Strict" in cookie and TOKEN not in cookie
        session = cookie.split(";")[0]
        code, jpg, _ = s.call("GET", "/api/camera.jpg", headers={"Cookie": session}, raw=True)
        assert code == 200 and cv2.imdecode(np.frombuffer(jpg, np.uint8), cv2.IMREAD_COLOR).shape == (480, 640, 3)
        assert s.call("POST", "/api/dock", headers={"Cookie": session})[0] == 202
        assert s.call("POST", "/api/stop", headers={"Cookie": session})[0] == 200


def test_bind_and_token_rules(monkeypatch):
    assert parse_bind("127.0.0.1:8080").loopback and parse_bind("[::1]:0").loopback
    assert not parse_bind("0.0.0.0:8080").loopback and parse_bind("localhost:1").loopback
    for bad in ("8080", "127.0.0.1:", "127.0.0.1:99999", "robot.local:8080", ":8080"):
        with pytest.raises(InputError, match="bind"):
            parse_bind(bad)
    with pytest.raises(InputError, match="needs a token"):
        resolve_token(None, parse_bind("0.0.0.0:8080"), env={})
    with pytest.raises(InputError, match="at least 16"):
        resolve_token("short", parse_bind("127.0.0.1:8080"), env={})
    assert resolve_token(None, parse_bind("0.0.0.0:8080"), env={TOKEN_ENV: TOKEN}) == TOKEN
    assert resolve_token("c" * 16, parse_bind("0.0.0.0:8080"), env={TOKEN_ENV: TOKEN}) == TOKEN
    assert resolve_token(None, parse_bind("127.0.0.1:8080"), env={}) is None
    cfg = Config()
    cfg.serve.token = TOKEN
    assert TOKEN not in dump_yaml(cfg) and "serve" in dump_yaml(cfg)  # config show, recordings


def test_cross_site_requests_are_refused_and_no_cors(served):
    evil = {"Origin": "http://evil.example"}
    code, body, hdrs = served.call("POST", "/api/dock", headers=evil)
    assert code == 403 and "origin" in body["error"] and "Access-Control-Allow-Origin" not in hdrs
    assert served.call("POST", "/api/dock", headers={"Sec-Fetch-Site": "cross-site"})[0] == 403
    assert served.call("GET", "/api/status", headers={"Host": "rebound.example:80"})[0] == 403  # DNS rebinding
    code, body, hdrs = served.call("GET", "/api/status", headers={"Origin": served.url})
    assert code == 200 and "Access-Control-Allow-Origin" not in hdrs
    code, page, hdrs = served.call("GET", "/", raw=True)
    assert code == 200 and hdrs["Content-Security-Policy"].startswith("default-src 'self'")
    assert served.service.status()["state"] == "Idle"


def test_openapi_schema_is_valid_and_covers_every_route(served):
    code, doc, _ = served.call("GET", "/api/openapi.json")
    assert code == 200 and doc == json.loads(json.dumps(schema()))
    validate_openapi(doc)
    routes = {(r.method.lower(), r.resource.canonical) for r in served.server.app.router.routes()
              if r.resource.canonical.startswith("/api/") and r.method != "HEAD"}
    documented = {(m, p) for p, ops in doc["paths"].items() for m in ops}
    assert routes == documented


def test_status_and_camera_streams(served):
    async def read():
        async with aiohttp.ClientSession() as http:
            async with http.get(served.url + "/api/status/stream") as r:
                assert r.status == 200 and r.headers["Content-Type"].startswith("text/event-stream")
                seqs = []
                while len(seqs) < 4:
                    line = await r.content.readline()
                    if line.startswith(b"data: "):
                        seqs.append(json.loads(line[6:])["seq"])
            async with http.get(served.url + "/api/camera.mjpg") as r:
                assert r.headers["Content-Type"] == "multipart/x-mixed-replace; boundary=frame"
                frames = []
                while len(frames) < 2:
                    assert await r.content.readline() == b"--frame\r\n"
                    assert (await r.content.readline()).startswith(b"Content-Type: image/jpeg")
                    n = int((await r.content.readline()).split(b":")[1])
                    await r.content.readline()
                    frames.append(await r.content.readexactly(n))
                    await r.content.readline()
            return seqs, frames

    seqs, frames = asyncio.run(read())
    assert seqs == sorted(seqs) and len(set(seqs)) == 4 and seqs[-1] - seqs[0] <= 6  # every cycle, or nearly
    imgs = [cv2.imdecode(np.frombuffer(f, np.uint8), cv2.IMREAD_COLOR) for f in frames]
    assert all(i.shape == (480, 640, 3) for i in imgs) and np.abs(imgs[0].astype(int) - imgs[1]).sum() > 0


def test_stream_clients_are_limited():
    cfg = Config()
    cfg.serve.max_stream_clients = 2

    async def go(url):
        async with aiohttp.ClientSession() as http:
            a = await http.get(url + "/api/status/stream")
            b = await http.get(url + "/api/camera.mjpg")
            c = await http.get(url + "/api/status/stream")
            codes = (a.status, b.status, c.status, (await c.json())["error"])
            for r in (a, b, c):
                r.close()
            return codes

    with Served(cfg) as s:
        codes = asyncio.run(go(s.url))
    assert codes[:3] == (200, 200, 503) and "too many stream clients" in codes[3]


def test_flood_of_1000_requests_rate_limited_and_the_loop_holds_its_deadlines():
    """The flood must not starve the loop: it keeps its rate and at most one cycle runs late.

    Run as `vdock serve` runs (its GIL switch interval), with the test process's own heap
    (hundreds of tests' garbage, which a served robot does not carry) frozen out of the
    collector.  One late cycle in the flood's ~5 is tolerated: a loaded CI machine gave one
    (stop 22), and a loop the server starves misses most of them.  The zero-miss figure is
    measured in `benchmarks/serve_clients.py` (its flood phase)."""
    switch = sys.getswitchinterval()
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    gc.collect()
    gc.freeze()
    try:
        with Served(speed=1.0) as s:
            loop = s.service.loop
            misses0, cycles0, t0 = loop.report.deadline_misses, s.service.seq, time.monotonic()
            answers: dict = {}

            async def flood():
                async with aiohttp.ClientSession(connector=aiohttp.TCPConnector(limit=50)) as http:
                    async def one(k):
                        method, path = [("GET", "/api/status"), ("POST", "/api/dock"), ("POST", "/api/cancel"),
                                        ("GET", "/api/camera.jpg"), ("GET", "/api/status"), ("POST", "/api/nope"),
                                        ("POST", "/api/dock"), ("GET", "/api/status"), ("POST", "/api/cancel"),
                                        ("GET", "/api/openapi.json")][k % 10]
                        async with http.request(method, s.url + path) as r:
                            await r.read()
                            answers.setdefault(path, []).append(r.status)
                    await asyncio.gather(*(one(k) for k in range(1000)))

            asyncio.run(flood())
            elapsed = time.monotonic() - t0
            cycles = s.service.seq - cycles0
            late = loop.report.deadline_misses - misses0
            assert sum(len(v) for v in answers.values()) == 1000
            assert set(answers["/api/status"]) == {200} and set(answers["/api/camera.jpg"]) == {200}
            assert set(answers["/api/nope"]) == {404}
            motion = answers["/api/dock"] + answers["/api/cancel"]
            assert set(motion) <= {202, 409, 429} and motion.count(429) >= len(motion) - 5 - 2 * elapsed - 2
            assert late <= 1, f"the loop missed {late} deadlines in {cycles} cycles during the flood"
            assert cycles >= 0.5 * elapsed * s.cfg.runtime.rate_hz, (cycles, elapsed)
            t = time.monotonic()
            assert s.call("POST", "/api/stop")[0] == 200 and time.monotonic() - t < 0.2  # never rate-limited
    finally:
        gc.unfreeze()
        sys.setswitchinterval(switch)


def test_deadman_stops_a_docking_nobody_watches():
    cfg = Config()
    cfg.serve.deadman_s = 0.6
    with Served(cfg) as s:
        assert s.call("POST", "/api/dock")[0] == 202
        t = time.monotonic()
        st = s.wait_for(lambda st: not st["active"], 5)  # polls the service directly, not over HTTP
        assert 0.5 <= time.monotonic() - t <= 1.5
        assert st["result"]["outcome"] == "stopped" and st["result"]["detail"].startswith("deadman")
        assert s.world.cmd_v == 0.0
        # a client that keeps polling keeps it going
        assert s.call("POST", "/api/dock")[0] == 202
        for _ in range(8):
            time.sleep(0.2)
            assert s.call("GET", "/api/status")[1]["active"]


def _serve(*args, env=None):
    return subprocess.Popen([sys.executable, "-m", "vdock.cli", "serve", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env={**os.environ, **(env or {})})


@pytest.mark.parametrize("sig, code, said", [(signal.SIGTERM, 0, "vdock serve: stopped, base at zero"),
                                             (signal.SIGINT, 130, "vdock serve: interrupted; stopped, base at zero")],
                         ids=["SIGTERM", "Ctrl-C"])
def test_cli_serves_and_stops_on_sigterm(tmp_path, sig, code, said):
    """SIGTERM (a service manager stopping it) exits 0; Ctrl-C exits 130 as every command (it
    exited 0); both stop the base first."""
    conf = tmp_path / "serve.yaml"
    conf.write_text(f"serve: {{token: {TOKEN}}}\n")
    p = _serve("--backend", "sim", "--bind", "127.0.0.1:0", "--config", str(conf))
    try:
        line = p.stderr.readline()
        port = int(re.search(r"console at http://127\.0\.0\.1:(\d+)/", line).group(1))
        import urllib.request
        req = urllib.request.Request(f"http://127.0.0.1:{port}/api/status",
                                     headers={"Authorization": f"Bearer {TOKEN}"})
        deadline = time.monotonic() + 20
        while True:
            with urllib.request.urlopen(req, timeout=5) as r:
                st = json.loads(r.read())
            if st["loop"]["alive"] or time.monotonic() > deadline:
                break
            time.sleep(0.1)
        assert st["state"] == "Idle" and st["loop"]["alive"]
        p.send_signal(sig)
        out, err = p.communicate(timeout=20)
    finally:
        p.kill()
    assert p.returncode == code and err.splitlines()[-1] == said and "Traceback" not in err, (p.returncode, err)


@pytest.mark.parametrize("args, env, why", [
    (["--bind", "0.0.0.0:8080"], {}, "needs a token"),
    (["--bind", "nonsense"], {}, "expected HOST:PORT"),
    (["--backend", "sim", "--bind", "0.0.0.0:0"], {TOKEN_ENV: "short"}, "at least 16"),
    (["--speed", "3"], {}, "--speed is for --backend sim or hil"),
])
def test_cli_bad_input_is_one_line_exit_2(args, env, why, monkeypatch, capsys):
    monkeypatch.delenv(TOKEN_ENV, raising=False)
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    rc = main(["serve", *args])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and why in err, err


def test_cli_port_in_use_is_one_line_exit_2(capsys):
    with socket.socket() as so:
        so.bind(("127.0.0.1", 0))
        so.listen()
        port = so.getsockname()[1]
        rc = main(["serve", "--backend", "sim", "--bind", f"127.0.0.1:{port}"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and f"127.0.0.1:{port}" in err, err


def test_cli_bad_bind_in_the_config_names_the_key(tmp_path, capsys):
    conf = tmp_path / "c.yaml"
    conf.write_text("serve: {bind: 'robot.local:8080'}\n")
    assert main(["serve", "--config", str(conf)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "serve.bind 'robot.local:8080': HOST must be an IP address" in err, err

"""The console in a real browser: headless Chromium (Debian's `chromium`) driven by Playwright.

Set VDOCK_CONSOLE_SHOT=docs/console.png to also write the README's screenshot.
"""

import os
import shutil
import time

import cv2
import numpy as np
import pytest
from serve_rig import Served

sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install '.[test]')")
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="no chromium on PATH (Debian: apt-get install chromium; "
                                                         ".ci/run installs it)")


def _png(data: bytes) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)


def _stop_latency(page, world, button: str, wait_s: float = 10.0):
    """Click ``button`` and return the seconds from its press (the click event in the page,
    Date.now) to the base's command first being (0, 0) in the world after it (stamped by
    time.time() when the command is set: the same clock), or None if no zero command came within
    ``wait_s``.  What Playwright spends driving the click (actionability checks, round trips to
    the browser) is not the console's: timed from before ``page.click``, the stop took 223 ms
    once with the suite on both cores (pytest-xdist)."""
    zeros = []

    def command(v_cm_s, w_rad_s, _command=world.command):
        _command(v_cm_s, w_rad_s)
        if world.cmd_v == 0.0 and world.cmd_w == 0.0:
            zeros.append(time.time())

    page.evaluate("""(id) => document.addEventListener("click", (e) => {
        if (e.target.id === id) window.pressedAt = Date.now(); }, {capture: true})""", button.lstrip("#"))
    world.command = command
    try:
        page.click(button)
        pressed = page.evaluate("window.pressedAt") / 1000.0  # whole ms, at or before the press
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline:
            after = [z for z in zeros if z >= pressed]
            if after:
                return after[0] - pressed
            time.sleep(0.01)
        return None
    finally:
        del world.command  # the World's own method again


def test_console_docks_and_stops_in_headless_chromium():
    expect = sync_api.expect
    shot = os.environ.get("VDOCK_CONSOLE_SHOT")
    with Served(start=(0.0, -220.0, 90.0), speed=3.0) as s, sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--disable-gpu"])
        try:
            page = browser.new_page(viewport={"width": 1300, "height": 940})
            problems, elsewhere = [], []
            page.on("pageerror", lambda e: problems.append(str(e)))
            page.on("console", lambda m: problems.append(m.text) if m.type == "error" else None)
            page.on("request", lambda r: None if r.url.startswith(s.url) else elsewhere.append(r.url))
            page.goto(s.url + "/")
            state = page.locator("#state")
            expect(state).to_have_text("Idle", timeout=10000)
            expect(page.locator("#link")).to_have_text("live")
            page.wait_for_function("document.getElementById('camera').naturalWidth === 640", timeout=10000)
            cam = page.locator("#camera")
            first = _png(cam.screenshot())
            time.sleep(0.6)
            second = _png(cam.screenshot())
            assert first.shape == second.shape and first.shape[0] > 200
            assert np.abs(first.astype(int) - second).mean() > 0.05, "the camera image did not change"

            expect(page.locator("#btn-undock")).to_be_disabled()
            page.click("#btn-dock")
            expect(state).to_have_text("Adistance", timeout=30000)
            expect(page.locator("#btn-cancel")).to_be_enabled()
            assert s.world.cmd_v > 0
            dt = _stop_latency(page, s.world, "#btn-stop")
            assert dt is not None and dt <= 0.2, dt
            expect(state).to_have_text("Stopped", timeout=5000)
            expect(page.locator("#cmd-v")).to_have_text("0.0")
            expect(page.locator("#result")).to_contain_text("stopped by console")
            s.wait_for(lambda st: abs(st["feedback"]["v_cm_s"]) < 0.1, 5)  # the base itself has stopped
            assert s.world.cmd_v == 0.0

            page.click("#btn-dock")
            if shot:  # close in, the chart full of the approach
                expect(state).to_have_text("Parking", timeout=60000)
                time.sleep(0.8)
                page.screenshot(path=shot)
            expect(state).to_have_text("Docked", timeout=60000)
            expect(page.locator("#docked")).to_have_text("docked")
            expect(page.locator("#btn-undock")).to_be_enabled()
            expect(page.locator("#btn-dock")).to_be_disabled()
            assert s.service.status()["docked"] and s.world.cmd_v == 0.0
            assert page.locator("#timeline div").count() >= 3
            assert problems == [] and elsewhere == []
        finally:
            browser.close()


def test_console_login_with_the_token_in_headless_chromium():
    token = "browser-test-token-0123456789abcdef"
    expect = sync_api.expect
    with Served(token=token) as s, sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--disable-gpu"])
        try:
            page = browser.new_page()
            problems = []
            page.on("console", lambda m: problems.append(m.text) if m.type == "error" else None)
            page.goto(s.url + "/")  # 401: the login page
            page.fill("#token", "not-the-token-at-all-nope")
            page.click("button[type=submit]")
            expect(page.locator("#login-error")).to_have_text("wrong token")
            page.fill("#token", token)
            page.click("button[type=submit]")
            expect(page.locator("#state")).to_have_text("Idle", timeout=10000)
            page.wait_for_function("document.getElementById('camera').naturalWidth === 640", timeout=10000)
            # the only errors: the two 401s (the page itself, the wrong token)
            assert len(problems) == 2 and all("401" in m for m in problems), problems
        finally:
            browser.close()

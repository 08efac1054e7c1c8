"""``vdock hw check``: probe each device, one line each; exit 0 only when all pass."""

from __future__ import annotations

import time

from vdock import config
from vdock.drivers.interfaces import DeviceError
from vdock.errors import VdockError


def _servo(cfg) -> str:
    from vdock.drivers import make_servo
    s = make_servo(cfg)
    try:
        s.read_angle_deg()
        return s.describe()
    finally:
        s.close()


def await_feedback(b, wait_s: float = 0.5, whole: bool = False):
    """The base's newest feedback and how many messages came since the call: at the first new one,
    or after ``wait_s`` with ``whole`` (to measure the rate); none in ``wait_s``: DeviceError."""
    f0 = b.feedback().seq
    t_end = time.monotonic() + wait_s
    while True:
        f = b.feedback()
        n = f.seq - f0
        if (n and not whole) or time.monotonic() >= t_end:
            break
        time.sleep(0.01)
    if n == 0:
        raise DeviceError(b.name if hasattr(b, "name") else "base", f"no feedback in {wait_s:g} s")
    return n, f


def await_frame(cfg, c, timeout_s: float = 2.0):
    """The camera's first frame, which must have the configured size; else DeviceError."""
    f0 = c.wait_first(timeout_s)
    mismatch = cfg.camera.size_mismatch(f0.image.shape[1], f0.image.shape[0])
    if mismatch:
        raise DeviceError(f"camera {cfg.camera.source}", mismatch)
    return f0


def _base(cfg) -> str:
    """OK with warnings listed; FAIL on no feedback, an e-stop or a fault (RC priority, standby included)."""
    from vdock.drivers import make_base
    from vdock.drivers.base.can_base import state_text
    b = make_base(cfg)
    name = getattr(b, "name", "base")
    try:
        n, f = await_feedback(b, 0.5, whole=True)
        cleared = getattr(b, "clears", 0)
        note = f"; 0x441 error clear sent {cleared}x" if cleared else ""
        if f.estop or f.fault:
            raise DeviceError(name, f"{state_text(f)}{note}")
        return f"{b.describe()}; feedback {n / 0.5:.0f} msg/s{note}"
    finally:
        b.close()


def _camera(cfg) -> str:
    from vdock.drivers import make_camera
    c = make_camera(cfg)
    try:
        f0 = await_frame(cfg, c, 2.0)
        time.sleep(0.5)
        f1 = c.latest()
        fps = (f1.seq - f0.seq) / max(1e-6, f1.stamp_s - f0.stamp_s) if f1 is not None and f1.seq > f0.seq else 0.0
        from vdock.drivers.camera.controls import report
        locks = report(getattr(c, "controls", []))
        locks = f"; {locks}" if locks else ""
        return (f"camera {cfg.camera.source}: {f0.image.shape[1]}x{f0.image.shape[0]}, {fps:.1f} fps measured"
                f"{locks}")
    finally:
        c.close()


def run_check(args) -> int:
    cfg = config.load(args.config)
    ok = True
    for name, probe in (("servo", _servo), ("base", _base), ("camera", _camera)):
        simulated = cfg.camera.source == "sim" if name == "camera" else getattr(cfg, name).protocol == "sim"
        if simulated:
            print(f"{name:6s} FAIL: protocol sim is the simulated robot, not a device")
            ok = False
            continue
        try:
            print(f"{name:6s} OK   {probe(cfg)}", flush=True)
        except (DeviceError, VdockError, OSError, ValueError) as exc:  # each device on its own: go on
            print(f"{name:6s} FAIL {exc}", flush=True)
            ok = False
    return 0 if ok else 3

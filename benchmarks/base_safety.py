"""How fast the base stops on the emulated AgileX (python-can virtual bus), real drivers, real clock:

- a stalled loop: the last ``send()`` to the emulated base's velocity reaching zero (the driver's
  ``base.send_deadline_s``; the base's own timeout would take 500 ms);
- a fault bit (under-voltage fault) raised in 0x211 during a HIL run at 20 Hz: to the loop's first
  zero 0x111 command, with the fault named (0x211 every 100 ms, as a Scout sends it).

    python3 benchmarks/base_safety.py [--trials 10]
"""

from __future__ import annotations

import argparse
import threading
import time
import uuid

import numpy as np

from vdock.config import Config
from vdock.drivers.base.can_base import AgileXBase
from vdock.drivers.servo.dynamixel2 import Dynamixel2Servo
from vdock.runtime import RealClock, RuntimeLoop
from vdock.sim.emulators import AgileXEmulator, DynamixelEmulator
from vdock.sim.scenario import Scenario
from vdock.sim.world import SimCamera, World


def stall_once() -> float:
    cfg = Config()
    ch = f"bench-{uuid.uuid4().hex[:6]}"
    emu = AgileXEmulator("virtual", ch)
    cfg.base.interface, cfg.base.channel = "virtual", ch
    base = AgileXBase(cfg.base)
    try:
        t_end = time.monotonic() + 0.5
        while time.monotonic() < t_end:
            base.send(20.0, 0.0)
            last = time.monotonic()
            time.sleep(0.05)
        while emu.v != 0.0 and time.monotonic() - last < 2.0:
            time.sleep(0.002)
        return emu.stopped_at - last
    finally:
        base.close()
        emu.close()


def fault_once() -> tuple[float, str]:
    cfg = Config()
    cfg.runtime.rate_hz, cfg.runtime.on_fault = 20.0, "exit"
    world = World(cfg, Scenario("b", (0.0, -150.0, 90.0)))
    dxl = DynamixelEmulator(1, world)
    ch = f"bench-{uuid.uuid4().hex[:6]}"
    agx = AgileXEmulator("virtual", ch, world)
    cfg.servo.protocol, cfg.servo.port = "dynamixel2", dxl.port
    cfg.base.protocol, cfg.base.interface, cfg.base.channel = "agilex", "virtual", ch
    servo, base = Dynamixel2Servo(cfg.servo), AgileXBase(cfg.base)
    loop = RuntimeLoop(cfg, SimCamera(world), servo, base, RealClock(), None, world.advance)
    mark = {}

    def fire():
        mark["t"] = time.monotonic()
        agx.raise_error(0x0100)

    timer = threading.Timer(1.5, fire)
    timer.start()
    try:
        rep = loop.run(max_time_s=5.0)
    finally:
        timer.cancel()
        for d in (servo, base, dxl, agx):
            d.close()
    zero = next(t for t, v, w in agx.commands if t >= mark["t"] and v == 0 and w == 0)
    return zero - mark["t"], rep.detail


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=10)
    n = ap.parse_args().trials
    stall = np.array([stall_once() for _ in range(n)]) * 1e3
    print(f"stalled loop -> base at zero: median {np.median(stall):.0f} ms, max {stall.max():.0f} ms "
          f"(deadline {Config().base.send_deadline_s * 1e3:.0f} ms; the base's own timeout 500 ms)")
    faults = [fault_once() for _ in range(n)]
    dt = np.array([f[0] for f in faults]) * 1e3
    print(f"fault bit -> zero command: median {np.median(dt):.0f} ms, max {dt.max():.0f} ms; cause: {faults[0][1]}")


if __name__ == "__main__":
    main()

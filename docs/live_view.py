"""Draw what docs/foxglove_layout.json shows, from a recording, with matplotlib: the camera
with its annotations, the dock from above, u_B and dl against l_set, the state timeline and
the commands.  Makes the README's docs/live_view.png:

    vdock sim --record runs/sim1.mcap && python3 docs/live_view.py runs/sim1.mcap docs/live_view.png
"""

from __future__ import annotations

import argparse
import json
import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from mcap_protobuf.decoder import DecoderFactory  # noqa: E402

STATES = ["Blind", "Aiming", "Adistance", "Atangent", "Around", "Gate", "Parking", "Docked"]


def _rgb(c) -> tuple:
    return (c.r, c.g, c.b)


def read(path: str, at_s: float):
    series: dict = {"t": [], "state": [], "u_B": [], "dl": [], "l_set": [], "v": [], "w": [], "servo": [], "x": [],
                    "y": [], "h": []}
    frame = ann = None
    t0 = None
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, ch, msg in reader.iter_messages(topics=["/vision/features", "/control/state", "/control/commands",
                                                       "/sim/truth"]):
            d = json.loads(msg.data)
            t0 = msg.log_time if t0 is None else t0
            if ch.topic == "/control/state":
                series["t"].append((msg.log_time - t0) / 1e9)
                series["state"].append(d["state"])
            elif ch.topic == "/vision/features":
                f = d["tracked"]
                series["u_B"].append(np.nan if f["u_B"] is None else f["u_B"])
                series["dl"].append(np.nan if f["dl"] is None else f["dl"])
                series["l_set"].append(d["l_set_px"])
            elif ch.topic == "/control/commands":
                series["v"].append(d["v_cm_s"])
                series["w"].append(d["w_rad_s"])
                series["servo"].append(d["servo_deg"])
            else:
                series["x"].append(d["x_cm"])
                series["y"].append(d["y_cm"])
                series["h"].append(math.radians(d["heading_deg"]))
        at_ns = t0 + int(at_s * 1e9)
        for _, ch, msg, m in reader.iter_decoded_messages(topics=["/camera/image", "/vision/annotations"],
                                                           starting_at=at_ns):
            if ch.topic == "/camera/image" and frame is None:
                frame = np.frombuffer(m.data, np.uint8).reshape(m.height, m.width, 3)[:, :, ::-1]
            elif ch.topic == "/vision/annotations" and ann is None:
                ann = m
            if frame is not None and ann is not None:
                break
    return series, frame, ann


def draw(path: str, out: str, at_s: float) -> None:
    s, frame, ann = read(path, at_s)
    t = np.array(s["t"])
    k = int(np.searchsorted(t, at_s))
    fig = plt.figure(figsize=(13, 7.2), layout="constrained")
    gs = fig.add_gridspec(3, 2, width_ratios=[1.25, 1], height_ratios=[1, 0.55, 1])
    ax = fig.add_subplot(gs[0:2, 0])
    ax.imshow(frame)
    for c in ann.circles:
        ax.add_patch(plt.Circle((c.position.x, c.position.y), c.diameter / 2, fill=False, color=_rgb(c.outline_color),
                                lw=1.5))
    for p in ann.points:
        xs, ys = [q.x for q in p.points], [q.y for q in p.points]
        if p.type == 2:  # LineLoop
            xs, ys = xs + xs[:1], ys + ys[:1]
        ax.plot(xs, ys, color=_rgb(p.outline_color), lw=1)
    for tx in ann.texts:
        ax.text(tx.position.x, tx.position.y, tx.text, color=_rgb(tx.text_color), fontsize=8,
                bbox={"facecolor": "black", "alpha": 0.6, "pad": 1, "lw": 0} if tx.background_color.a else None)
    ax.set_title(f"/camera/image + /vision/annotations at t = {t[k]:.1f} s", fontsize=9)
    ax.axis("off")
    ax = fig.add_subplot(gs[2, 0])
    ax.plot(s["x"], s["y"], color="#4e98e2", lw=1, label="true path")
    th = np.linspace(0, 2 * np.pi, 200)
    ax.plot(40 * np.cos(th), 40 * np.sin(th), color="#3c3", lw=0.8, label="R_g")
    ax.plot([-5, 0, 5], [5, 0, 5], color="#d22", lw=2, label="marker")
    ax.plot([-15, 15], [0, 0], color="#f90", lw=2, label="entrance")
    x, y, h = s["x"][k], s["y"][k], s["h"][k]
    b = h + math.radians(s["servo"][max(0, k - 1)])
    ax.plot([x, x + 400 * math.cos(b)], [y, y + 400 * math.sin(b)], color="#cc0", lw=0.8, label="camera ray")
    ax.plot(x, y, "s", color="#259", ms=7)
    ax.set_aspect("equal")
    ax.set_xlim(min(s["x"]) - 30, max(max(s["x"]), 60) + 30)
    ax.set_ylim(min(s["y"]) - 30, 60)
    ax.set_title("/sim/scene from above (cm)", fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    ax = fig.add_subplot(gs[0, 1])
    ax.plot(t, s["u_B"], label="u_B", color="#4e98e2")
    ax.plot(t, s["dl"], label="dl", color="#f5774d")
    ax.plot(t, s["l_set"], label="l_set", color="#888", ls="--")
    ax.set_ylabel("px")
    ax.set_title("u_B and dl against l_set", fontsize=9)
    ax.legend(fontsize=7, ncol=3)
    ax = fig.add_subplot(gs[1, 1], sharex=ax)
    idx = [STATES.index(x) if x in STATES else -1 for x in s["state"]]
    ax.scatter(t, idx, c=idx, cmap="tab10", vmin=0, vmax=9, s=4)
    ax.set_yticks(range(len(STATES)), STATES, fontsize=7)
    ax.set_title("/control/state", fontsize=9)
    ax = fig.add_subplot(gs[2, 1], sharex=ax)
    ax.plot(t, s["v"], label="v (cm/s)", color="#3a3")
    ax.plot(t, np.degrees(s["w"]), label="w (deg/s)", color="#c4a")
    ax.plot(t, s["servo"], label="servo (deg)", color="#db2")
    ax.set_xlabel("t (s)")
    ax.set_title("/control/commands", fontsize=9)
    ax.legend(fontsize=7, ncol=3)
    for a in fig.axes[2:]:
        a.axvline(t[k], color="k", lw=0.5, alpha=0.5)
    fig.savefig(out, dpi=90)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("recording")
    ap.add_argument("out")
    ap.add_argument("--at", type=float, default=18.0, metavar="S", help="the camera frame at this time")
    a = ap.parse_args()
    draw(a.recording, a.out, a.at)


if __name__ == "__main__":
    main()

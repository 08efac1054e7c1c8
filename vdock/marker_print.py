"""The printable marker: both panels as one strip, 1:1, to fold 90 deg at the spine.

Unfolded, the left panel (outer green, red, spine) and the right panel (spine,
blue, outer yellow) form one strip 2 x panel_length wide; the bands run from
the bottom of the white band to the top of the black one.  The sheet carries
vertex marks, a 10 cm scale bar and the fold and mounting instructions.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from vdock.config import Config  # noqa: E402

CM = 1 / 2.54


def _rgb(c: list[float]) -> tuple[float, float, float]:
    return (c[0] / 255, c[1] / 255, c[2] / 255)


def draw_marker_sheet(cfg: Config, out: Path) -> None:
    b, col = cfg.benchmark, cfg.benchmark.colours
    L = b.panel_length_cm
    from vdock.benchmark import Marker

    m = Marker.of(b)
    sv_l, sv_r = m.left.vertex_offset_cm, m.right.vertex_offset_cm
    z_col0, z_col1 = b.height_cm - b.border_cm, b.height_cm
    z_top, z_bot = z_col1 + b.top_band_cm, z_col0 - b.bottom_band_cm
    strip_w, strip_h = 2 * L, z_top - z_bot
    margin = 2.5
    page_w, page_h = max(29.7, strip_w + 2 * margin), max(21.0, strip_h + 8.0)  # A4 landscape
    fig = plt.figure(figsize=(page_w * CM, page_h * CM))
    ax = fig.add_axes([0, 0, 1, 1])
    ax.set_xlim(0, page_w)
    ax.set_ylim(0, page_h)
    ax.axis("off")
    x0 = (page_w - strip_w) / 2  # left end of the strip; the spine is at x0 + L
    y0 = page_h - 2.0 - strip_h  # bottom of the white band
    sp = x0 + L

    def rect(xa: float, xb: float, za: float, zb: float, c: list[float]) -> None:
        ax.add_patch(Rectangle((xa, y0 + za - z_bot), xb - xa, zb - za, facecolor=_rgb(c), edgecolor="none"))

    rect(x0, x0 + strip_w, z_col1, z_top, col.black)
    rect(x0, x0 + strip_w, z_bot, z_col0, col.white)
    rect(x0, sp - sv_l, z_col0, z_col1, col.green)
    rect(sp - sv_l, sp, z_col0, z_col1, col.red)
    rect(sp, sp + sv_r, z_col0, z_col1, col.blue)
    rect(sp + sv_r, x0 + strip_w, z_col0, z_col1, col.yellow)
    ax.add_patch(Rectangle((x0, y0), strip_w, strip_h, fill=False, edgecolor="0.5", lw=0.3))
    # vertex marks: small ticks above the junctions, in the margin
    for name, x in (("L", sp - sv_l), ("B", sp), ("R", sp + sv_r)):
        yt = y0 + strip_h
        ax.plot([x, x], [yt + 0.2, yt + 0.8], color="k", lw=0.6)
        ax.text(x, yt + 1.0, name, ha="center", va="bottom", fontsize=9)
        ax.plot([x, x], [y0 - 0.8, y0 - 0.2], color="k", lw=0.6)
    # fold line at the spine
    ax.plot([sp, sp], [y0 - 1.5, y0 + strip_h + 2.2], color="k", lw=0.6, ls=(0, (4, 3)))
    ax.text(sp, y0 - 1.7, "fold 90 deg here: mountain fold, print outside; the spine faces the robot",
            ha="center", va="top", fontsize=8)
    # scale bar
    sx, sy = x0, y0 - 3.2
    ax.add_patch(Rectangle((sx, sy), 10.0, 0.3, facecolor="k"))
    for i in range(11):
        ax.plot([sx + i, sx + i], [sy, sy + (0.6 if i % 5 == 0 else 0.45)], color="k", lw=0.4)
    ax.text(sx + 5, sy - 0.3, "10 cm: measure after printing (print at 100 %, no fit-to-page)", ha="center",
            va="top", fontsize=8)
    lines = [
        f"vdock V marker. Panels {L:g} cm each; colour band {b.border_cm:g} cm (= l_B); "
        f"vertices at {b.height_cm:g} cm above the ground.",
        f"Mount: bottom edge of the strip {z_bot:g} cm above the floor, the spine vertical above the centre of "
        f"the entrance, the two panels at 90 deg,",
        f"each {45:g} deg from the entrance line, opening into the station. Back faces mid grey. "
        f"Glue to foam board before folding.",
    ]
    for i, t in enumerate(lines):
        ax.text(margin, 0.3 + 0.5 * (len(lines) - 1 - i), t, fontsize=7.5, va="bottom")
    fig.savefig(out)
    plt.close(fig)

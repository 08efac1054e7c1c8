"""Subpixel junctions of the marker: the fine stage of the detector, batched.

A *junction job* is one vertical colour border (B's spine, L's green|red,
R's blue|yellow) between two coarse segments.  For every job the border is
located in a few rows by the area method and fitted with a line; then the
band's top (and, for B, bottom) edge is located in a few columns on each side
of the border and fitted with lines evaluated at the border.  The junction is
where the border meets the top edge, dl the border's length.

All jobs of a frame go through each step together (one gather, one profile,
one edge location and one grouped line fit per step), because at these sizes
the cost is the number of numpy calls, not the pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable, Optional, Sequence

import numpy as np

from vdock.vision.kernels import refine_profiles

# BGR channel weights of the scalar used across each kind of edge.
_B, _G, _R = (1.0, 0, 0), (0, 1.0, 0), (0, 0, 1.0)
TOP = {"red": _R, "blue": _B, "green": _G, "yellow": (0, 0.5, 0.5)}  # black -> colour
BOTTOM = {"red": (0.5, 0.5, 0), "blue": (0, 0.5, 0.5), "green": (0.5, 0, 0.5), "yellow": _B}  # colour -> white
BORDER = {("red", "blue"): (-1.0, 0, 1.0), ("green", "red"): (0, -1.0, 1.0), ("blue", "yellow"): (-1.0, 0, 1.0),
          ("bg", "blue"): (1.0, 0, -1.0), ("red", "bg"): (-1.0, 0, 1.0)}
# Which way each border's scalar steps, left to right: a red|blue border falls (R - B),
# a silhouette rises into blue and falls out of red (blue and red have the largest B - R and
# R - B there are), so the edge of the next colour in a strip (blue|yellow behind an S1 blue
# strip seen against a blue wall) cannot pass for the border.  Band edges all rise.
BORDER_SIGN = {("red", "blue"): -1, ("green", "red"): 1, ("blue", "yellow"): 1, ("bg", "blue"): 1, ("red", "bg"): -1}
_LUM = (1.0, 1.0, 1.0)
EDGE_NOISE_PX = 0.25  # nominal sd of one row's edge position, for the slope prior's weight


@dataclass
class Segment:
    """A coarse colour segment with the marker's banding (full-resolution pixels)."""

    colour: str
    x: float  # bbox: the first column (whole coarse pixels from the search; refined seeds are fractional)
    y: float
    w: float
    h: float
    top_l: float  # row of the band top at the segment's left and right columns
    top_r: float
    bot_l: float
    bot_r: float
    score: float
    # BGR black and white references of the segment's band (coarse search only): the colour
    # model classifies what lies beside the segment against them (same panel, same light)
    kref: Optional[tuple] = None
    wref: Optional[tuple] = None
    # the coarse box (x, y, w, h) and class id it was found as, for taking kref / wref from the
    # coarse search's reference images when they are first needed
    coarse: Optional[tuple] = field(default=None, repr=False)

    @property
    def left(self) -> float:
        return self.x - 0.5

    @property
    def right(self) -> float:
        return self.x + self.w - 0.5


@dataclass
class VertexFit:
    u: float  # junction, raw (distorted) pixels
    v: float
    v_bottom: float  # where the border line ends at the band's bottom edge
    u_bottom: float
    rms: float  # of the border line fit, px
    # silhouettes: rows of the colour band in which the border was found, and rows of the black
    # and white bands whose edge agreed with it
    colour_rows: int = 0
    black_rows: int = 0
    white_rows: int = 0


def shifted(seg: Segment, du: float) -> Segment:
    """``seg`` moved ``du`` px sideways."""
    return replace(seg, x=seg.x + du)


def seeds_from_fits(kind: str, red: Optional[Segment], blue: Optional[Segment], fits: dict) -> tuple:
    """The segments of a detection with their edges moved onto the refined borders and band rows.

    A segment's vertical edges are its borders (B, and L or R where found), its
    top and bottom rows at each end the band edges found there; an edge with no
    fit moves with B.  These start the next frame's refinement when tracking.
    """
    fb = fits["B"]
    ub = 0.5 * (fb.u + fb.u_bottom)

    def moved(seg: Segment, side_b: str, other: Optional[VertexFit]) -> Segment:
        # side_b: which end of seg is B ("right" for red, "left" for blue)
        if side_b == "right":
            d_top, d_bot, du = fb.v - seg.top_r, fb.v_bottom - seg.bot_r, ub - seg.right
            far_top, far_bot, far_u = seg.top_l + d_top, seg.bot_l + d_bot, seg.left + du
        else:
            d_top, d_bot, du = fb.v - seg.top_l, fb.v_bottom - seg.bot_l, ub - seg.left
            far_top, far_bot, far_u = seg.top_r + d_top, seg.bot_r + d_bot, seg.right + du
        if other is not None:  # L or R: its junction is the far end's top, its border the far edge
            far_bot += other.v - far_top
            far_top, far_u = other.v, 0.5 * (other.u + other.u_bottom)
        left, right = (far_u, ub) if side_b == "right" else (ub, far_u)
        tl, tr = (far_top, fb.v) if side_b == "right" else (fb.v, far_top)
        bl, br = (far_bot, fb.v_bottom) if side_b == "right" else (fb.v_bottom, far_bot)
        y = min(tl, tr) - 0.5
        return Segment(seg.colour, left + 0.5, y, right - left, max(bl, br) + 0.5 - y, tl, tr, bl, br, seg.score)

    r = moved(red, "right", fits.get("L")) if red is not None and kind != "S1" else None
    b = moved(blue, "left", fits.get("R")) if blue is not None and kind != "S2" else None
    return r, b


@dataclass
class JunctionJob:
    """The border between ``left`` (its right edge) and ``right`` (its left edge).

    Either segment may be None; ``pair`` names the colours on the two sides
    (``bg`` for the unknown background of a silhouette), which pick the
    scalars each edge is located in.  ``need_bottom``: B needs the band's
    bottom edge (dl), L and R only the junction.
    """

    left: Optional[Segment]
    right: Optional[Segment]
    pair: tuple[str, str]
    need_bottom: bool = True


def median(a: np.ndarray) -> float:
    """Median of a small 1-D array (np.median's overhead is ~10x the work here)."""
    a = np.sort(a)
    n = len(a)
    return float(a[n // 2]) if n % 2 else 0.5 * float(a[n // 2 - 1] + a[n // 2])


def _agree(values: list, tol: float, wide_px: float = 6.0) -> Optional[list]:
    """The band-edge rows of a junction's two sides, (row, segment width) each, if they agree.

    They meet at the junction: sides more than ``tol`` apart are not the same
    border's (a clutter blob of the other colour beside a silhouette) unless one
    side's segment is narrower than ``wide_px``, whose few columns sit in the
    blur of the border; then the wide side's rows are kept.
    """
    rows = [v for v, _ in values]
    if max(rows) - min(rows) <= tol:
        return rows
    wide = [v for v, w in values if w >= wide_px]
    if len(wide) == len(values):
        return None
    return wide or rows


class JunctionRefiner:
    """Batched subpixel refinement of junction jobs in one frame."""

    def __init__(self, edge_halfwidth_px: int, max_rms_px: float = 1.5, border_slope_sd: float = 0.01,
                 vertical_slope: Optional[Callable[[np.ndarray, np.ndarray], np.ndarray]] = None):
        """``vertical_slope(u, v)``: du/dv of the image of a vertical line through raw pixel (u, v),
        the border's prior slope (None: 0, an undistorted camera)."""
        self.r_cfg = int(edge_halfwidth_px)
        self.max_rms_px = float(max_rms_px)
        self.ridge = (EDGE_NOISE_PX / float(border_slope_sd)) ** 2
        self.vertical_slope = vertical_slope

    # ---------------------------------------------------------------- border
    def _border_setup(self, job: JunctionJob, H: int):
        left, right, pair = job.left, job.right, job.pair
        if left is not None and right is not None:
            u0 = 0.5 * (left.right + right.left)
            top0, bot0 = 0.5 * (left.top_r + right.top_l), 0.5 * (left.bot_r + right.bot_l)
        elif left is not None:
            u0, top0, bot0 = left.right, left.top_r, left.bot_r
        else:
            u0, top0, bot0 = right.left, right.top_l, right.bot_l
        h = bot0 - top0
        if h < 3:
            return None
        widths = [s.w for s in (left, right) if s is not None]
        r = int(max(2, min(self.r_cfg, min(widths) // 2 - 1)))
        if left is not None and right is not None:  # a gap (a blurred spine): the window spans it
            r = max(r, min(int(math.ceil(0.5 * (right.left - left.right))) + 2, self.r_cfg + int(h // 2)))
        # rows in the middle of the colour band; for a silhouette also rows of the black and
        # white bands (the spine is their edge too), which keep the edge visible against a
        # wall of the segment's own colour (plain Python: a dozen numbers)
        nrow = min(12, max(2, int(0.4 * h)))  # spacing >= 1 px
        step = (0.4 * h) / (nrow - 1)
        rows = [round(top0 + 0.3 * h + step * i) for i in range(nrow)]
        sil = "bg" in pair
        if sil:
            nb = min(6, max(1, int(0.3 * h)))
            f = [i / (nb - 1) for i in range(nb)] if nb > 1 else [0.0]
            rows += [round(top0 - 0.6 * h + 0.4 * h * x) for x in f]
            rows += [round(bot0 + 0.2 * h + 0.4 * h * x) for x in f]
        keep = [0 <= r < H for r in rows]
        # each row's role: 1 the colour band, 2 the black band, 3 the white band
        roles = [1] * nrow + ([2] * nb + [3] * nb if sil else [])
        roles = np.array([ro for ro, k in zip(roles, keep) if k]) if sil else None
        rows = [r for r, k in zip(rows, keep) if k]
        if len(rows) < 2:
            return None
        return dict(u=u0, mid=0.5 * (top0 + bot0), h=h, r=r, rows=rows, sil=sil, roles=roles)

    # ---------------------------------------------------------------- band edges
    def _band_groups(self, job: JunctionJob, st: dict, W: int, H: int) -> list:
        """Columns near the border on each side with a known colour, for the top (and bottom) edge.

        Columns are placed from the coarse border ``st["u"]``; each is a vertical window centred
        on the coarse band row interpolated at its column.  Returns, per group: edge index (0 top,
        1 bottom), the coarse band row at the border end of the segment, cols, window starts,
        rv, channel weights, the segment's width.
        """
        rv = int(max(2, min(self.r_cfg, 0.35 * st["h"])))
        K = 2 * rv + 1
        out = []
        for side, seg, colour in (("left", job.left, job.pair[0]), ("right", job.right, job.pair[1])):
            if seg is None or colour == "bg":
                continue
            span = seg.w
            n = int(max(1, min(6, span - 3)))
            stp = max(1.0, (span - 3) / n)
            sgn = -1.0 if side == "left" else 1.0
            s_left, den = seg.left, max(1.0, seg.w - 1.0)
            edges = (("top", TOP), ("bottom", BOTTOM))[:2 if job.need_bottom else 1]
            for gi, (which, table) in enumerate(edges):
                a, b = (seg.top_l, seg.top_r) if which == "top" else (seg.bot_l, seg.bot_r)
                ub = st["u"]
                cols, r0s = [], []
                first = min(2.0, 0.5 * span)  # a strip of 2 px (a panel seen edge-on): its middle
                for i in range(n):
                    c = round(ub + sgn * (first + i * stp))
                    t = min(max((c - s_left) / den, 0.0), 1.0)
                    r0 = round(a + (b - a) * t) - rv
                    if 0 <= c < W and r0 >= 0 and r0 + K <= H:
                        cols.append(c)
                        r0s.append(r0)
                if cols:
                    out.append((gi, b if side == "left" else a, cols, r0s, rv, table[colour], seg.w))
        return out

    # ---------------------------------------------------------------- public
    def refine(self, img: np.ndarray, jobs: Sequence[JunctionJob]) -> list[Optional[VertexFit]]:
        """One VertexFit (raw pixels) or None per job.

        Every border row and every band-edge column is a 1-D profile; all of
        them are gathered, located and fitted together (two passes: the second
        re-centres the windows that the first found off-centre).  Band columns
        are placed from the coarse border, which is within a pixel or so.
        """
        H, W = img.shape[:2]
        setups = [self._border_setup(job, H) for job in jobs]
        # profile k: kn samples from ``start`` along a row (border) or down a column (band edge) at
        # the fixed coordinate t; group g; fitted as e = a + b t, e the edge along the profile.
        # Per profile only start and t; the rest is per group, expanded by the group label
        stl, tl, counts, gtab = [], [], [], []  # gtab: dr, window, half, rowwise, sign, weights
        groups = []  # (job, "border" or edge index, v at which a band group takes ub, border rows or segment width)
        sil_fix = []  # (group, row roles) of silhouettes: their band rows differ from the colour rows
        for j, (job, st) in enumerate(zip(jobs, setups)):
            if st is None:
                continue
            u0, r = st["u"], st["r"]
            # a strip of 2 px on one side (a panel seen edge-on, in a silhouette or beside the
            # other panel): the window is centred on the other side's pixel, so that the strip
            # side's two plateau samples are the strip
            narrow_r = job.right is not None and job.right.w < 4 and (job.left is None or job.left.w >= 4)
            narrow_l = job.left is not None and job.left.w < 4 and (job.right is None or job.right.w >= 4)
            centre = math.floor(u0) if narrow_r else math.ceil(u0) if narrow_l else round(u0)
            c0 = int(centre) - r
            if c0 < 0 or c0 + 2 * r + 1 > W:
                setups[j] = None
                continue
            m = len(st["rows"])
            groups.append((j, "border", None, slice(len(stl), len(stl) + m)))
            if st["sil"]:
                sil_fix.append((len(groups) - 1, st["roles"]))
            stl += [c0] * m
            tl += st["rows"]
            counts.append(m)
            gtab.append((0, 2 * r + 1, r, int(st["sil"]), BORDER_SIGN[job.pair]) + BORDER[job.pair])
            for gi, vb, cols, r0s, rv, wt, sw in self._band_groups(job, st, W, H):
                groups.append((j, gi, vb, sw))
                stl += r0s
                tl += cols
                counts.append(len(cols))
                gtab.append((1, 2 * rv + 1, rv, 1, 1) + tuple(wt))
        if not groups:
            return [None] * len(jobs)
        ng = len(groups)
        g = np.repeat(np.arange(ng), counts)
        start, ti = np.array([stl, tl], np.int64)
        gt = np.array(gtab)[g]  # (N, 8) float64
        vertical = gt[:, 0] > 0  # band-edge profiles run down a column, border profiles along a row
        kn, half = gt[:, 1].astype(np.int64), gt[:, 2].astype(np.int64)
        sg, wts = gt[:, 4].copy(), gt[:, 5:].copy()
        role = np.zeros(len(g), np.int64)
        for k, roles in sil_fix:  # a silhouette's black and white band rows: luminance, either way
            sl = groups[k][3]
            role[sl] = roles
            band = sl.start + np.flatnonzero(roles != 1)
            sg[band] = 0.0
            wts[band] = _LUM
        border_groups = [(k, grp[3], setups[grp[0]]) for k, grp in enumerate(groups) if grp[1] == "border"]
        # the border's slope: a MAP estimate around the lens model's slope of a vertical line
        bk = [k for k, _, _ in border_groups]
        ridge, mean, mid, rad = np.zeros(ng), np.zeros(ng), np.zeros(ng), np.zeros(ng, np.int64)
        is_border = np.zeros(ng, np.bool_)
        is_border[bk] = True
        ridge[bk] = self.ridge
        mid[bk] = [st["mid"] for _, _, st in border_groups]
        rad[bk] = [st["r"] for _, _, st in border_groups]
        if self.vertical_slope is not None:
            mean[bk] = self.vertical_slope(np.array([st["u"] for _, _, st in border_groups]), mid[bk])
        # borders need contrast too: a window on one colour (a seed that missed) has no edge
        fa, fb, cnt, rms, nrows = (x.tolist() for x in refine_profiles(
            np.ascontiguousarray(img), start, ti, g, ng, vertical, kn, half, gt[:, 3] <= 0, sg, wts,
            np.where(vertical, 8.0, 20.0), role, is_border, mid, rad, mean, ridge, 3.0))
        sil_rows = {k: tuple(nrows[k]) for k, _, st in border_groups if st["sil"]}  # colour, black, white
        # assemble
        lines: dict = {}
        tops: dict = {}
        for k, (j, kind, vb, _) in enumerate(groups):
            if kind == "border" and cnt[k] >= 1 and rms[k] <= self.max_rms_px:
                lines[j] = (fa[k], fb[k], rms[k], sil_rows.get(k, (0, 0, 0)))
        for k, (j, kind, vb, vb_w) in enumerate(groups):
            if kind == "border" or cnt[k] < 1 or j not in lines:
                continue
            a_u, b_u = lines[j][:2]
            ub = a_u + b_u * vb
            v = fa[k] + fb[k] * ub
            v = fa[k] + fb[k] * (a_u + b_u * v)  # one fixed-point step onto the border
            tops.setdefault((j, kind), []).append((v, vb_w))
        out: list[Optional[VertexFit]] = []
        for j, job in enumerate(jobs):
            vt = tops.get((j, 0))
            if j not in lines or not vt:
                out.append(None)
                continue
            vbt = tops.get((j, 1)) if job.need_bottom else None
            if job.need_bottom and not vbt:
                out.append(None)
                continue
            tol = max(2.5, 0.2 * setups[j]["h"])
            vt, vbt = _agree(vt, tol), _agree(vbt, tol) if vbt else None
            if vt is None or (job.need_bottom and vbt is None):
                out.append(None)
                continue
            v_top = sum(vt) / len(vt)
            if job.need_bottom:
                v_bot = sum(vbt) / len(vbt)
            else:
                v_bot = setups[j]["mid"] + 0.5 * setups[j]["h"]  # L and R: only the junction is a feature
            if v_bot - v_top < 2:
                out.append(None)
                continue
            a_u, b_u, rms_j, (nc, nk, nw) = lines[j]
            out.append(VertexFit(a_u + b_u * v_top, v_top, v_bot, a_u + b_u * v_bot, rms_j, nc, nk, nw))
        return out

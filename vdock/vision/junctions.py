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

from dataclasses import dataclass, field, replace
from typing import Callable, Optional, Sequence

import numpy as np

from vdock.srgb import light_of_levels
from vdock.vision.junction_kernels import assemble_fits, plan_profiles, refine_jobs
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
# the pairs' rows in the compiled planner's tables (vision/junction_kernels)
PAIRS = (("red", "blue"), ("green", "red"), ("blue", "yellow"), ("bg", "blue"), ("red", "bg"))
_BORDER_W = np.array([BORDER[p] for p in PAIRS], np.float64)
_BORDER_SIGN = np.array([BORDER_SIGN[p] for p in PAIRS], np.float64)
_SIDE_BG = np.array([[c == "bg" for c in p] for p in PAIRS], np.bool_)
_SIDE_W = np.array([[[(0.0, 0.0, 0.0)] * 2 if c == "bg" else [TOP[c], BOTTOM[c]] for c in p] for p in PAIRS], np.float64)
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


class JunctionRefiner:
    """Batched subpixel refinement of junction jobs in one frame."""

    RAMP_MAX_PX = 12  # the widest border window's half-width: a 15-px motion blur and its plateaus

    def __init__(self, edge_halfwidth_px: int, max_rms_px: float = 1.5, border_slope_sd: float = 0.01,
                 vertical_slope: Optional[Callable[[np.ndarray, np.ndarray], np.ndarray]] = None,
                 response: str = "srgb", strip_max_px: float = 4.5):
        """``vertical_slope(u, v)``: du/dv of the image of a vertical line through raw pixel (u, v),
        the border's prior slope (None: 0, an undistorted camera).  ``response``: how the camera's
        levels follow the light (:mod:`vdock.srgb`); borders are located in linear light.
        ``strip_max_px``: a silhouette's segment up to this wide is a strip (a panel seen edge-on:
        two coarse columns, the detector's own rule)."""
        self.strip_max_px = float(strip_max_px)
        self.tone = light_of_levels(response)
        self.r_cfg = int(edge_halfwidth_px)
        self.max_rms_px = float(max_rms_px)
        self.ridge = (EDGE_NOISE_PX / float(border_slope_sd)) ** 2
        self.vertical_slope = vertical_slope

    # ---------------------------------------------------------------- public
    def refine(self, img: np.ndarray, jobs: Sequence[JunctionJob]) -> list[Optional[VertexFit]]:
        """One VertexFit (raw pixels) or None per job.

        Every border row and every band-edge column is a 1-D profile; all of
        them are gathered, located and fitted together (up to four passes: the later
        ones re-centre the windows that the first found off-centre, and widen a border's
        window that a blurred step fills).  Band columns are placed from the coarse
        border, which is within a pixel or so.

        The border: rows in the middle of the colour band (for a silhouette also rows of
        the black and white bands, whose edge the spine is too, which keep it visible against
        a wall of the segment's own colour), in a window as wide as the narrower segment allows;
        beside a 2-px strip (a panel seen edge-on) it is centred on the other side's pixel.  The
        band edges: up to six columns on each side with a known colour, each a vertical window
        centred on the coarse band row there.  (:func:`vdock.vision.junction_kernels.plan_profiles`)
        """
        J = len(jobs)
        segs = np.zeros((J, 2, 7))
        for j, job in enumerate(jobs):
            for side, s in enumerate((job.left, job.right)):
                if s is not None:
                    segs[j, side] = (1.0, s.x - 0.5, s.w, s.top_l, s.top_r, s.bot_l, s.bot_r)
        code = np.array([PAIRS.index(job.pair) for job in jobs], np.int64)
        need_bottom = np.array([job.need_bottom for job in jobs], np.bool_)
        img = np.ascontiguousarray(img)
        if self.vertical_slope is None:  # (in one compiled call)
            res = refine_jobs(img, segs, code, need_bottom, self.r_cfg, self.RAMP_MAX_PX, _BORDER_W, _BORDER_SIGN,
                              _SIDE_W, _SIDE_BG, self.ridge, self.strip_max_px, self.max_rms_px, self.tone)
        else:
            res = self._refine_with_slopes(img, segs, code, need_bottom)
        return [VertexFit(*r[1:6], int(r[6]), int(r[7]), int(r[8])) if r[0] else None for r in res.tolist()]

    def _refine_with_slopes(self, img: np.ndarray, segs: np.ndarray, code: np.ndarray,
                            need_bottom: np.ndarray) -> np.ndarray:
        """:func:`vdock.vision.junction_kernels.refine_jobs` with the border's slope prior from
        the lens model (``vertical_slope``, in Python) between the plan and the profiles."""
        H, W = img.shape[:2]
        (start, ti, g, role, vertical, kn, half, pooled, sg, wts, min_contrast, gjob, gkind, gvb, gsw, is_border, mid,
         rad, rmax, peer, ridge, ok, ju, jmid, jh, toward) = plan_profiles(
            segs, code, need_bottom, H, W, self.r_cfg, self.RAMP_MAX_PX, _BORDER_W, _BORDER_SIGN, _SIDE_W, _SIDE_BG,
            self.ridge, self.strip_max_px)
        if not len(gjob):
            return np.zeros((segs.shape[0], 9))
        # the border's slope: a MAP estimate around the lens model's slope of a vertical line
        mean = np.zeros(len(gjob))
        bk = np.flatnonzero(is_border)
        mean[bk] = self.vertical_slope(ju[gjob[bk]], mid[bk])
        # borders need contrast too: a window on one colour (a seed that missed) has no edge
        fa, fb, cnt, rms, nrows = refine_profiles(
            img, start, ti, g, len(gjob), vertical, kn, half, pooled, sg, wts, min_contrast,
            role, is_border, mid, rad, rmax, peer, mean, ridge, 3.0, self.max_rms_px, self.tone, toward)
        return assemble_fits(gjob, gkind, gvb, gsw, fa, fb, cnt, rms, nrows, ok, need_bottom, jmid, jh,
                             self.max_rms_px)

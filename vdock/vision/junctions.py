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

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from vdock.vision.edges import fit_lines_grouped

# BGR channel weights of the scalar used across each kind of edge.
_B, _G, _R = (1.0, 0, 0), (0, 1.0, 0), (0, 0, 1.0)
TOP = {"red": _R, "blue": _B, "green": _G, "yellow": (0, 0.5, 0.5)}  # black -> colour
BOTTOM = {"red": (0.5, 0.5, 0), "blue": (0, 0.5, 0.5), "green": (0.5, 0, 0.5), "yellow": _B}  # colour -> white
BORDER = {("red", "blue"): (-1.0, 0, 1.0), ("green", "red"): (0, -1.0, 1.0), ("blue", "yellow"): (-1.0, 0, 1.0),
          ("bg", "blue"): (1.0, 0, -1.0), ("red", "bg"): (-1.0, 0, 1.0)}
_LUM = (1.0, 1.0, 1.0)
PLATEAU = 2  # samples at each end of a window that estimate the levels on either side


@dataclass
class Segment:
    """A coarse colour segment with the marker's banding (full-resolution pixels)."""

    colour: str
    x: int  # bbox: left edge of the first column
    y: int
    w: int
    h: int
    top_l: float  # row of the band top at the segment's left and right columns
    top_r: float
    bot_l: float
    bot_r: float
    score: float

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


def _step_edges(prof: np.ndarray, kn: np.ndarray, job: np.ndarray, rowwise,
                min_contrast, n_jobs: int) -> np.ndarray:
    """Area-method edge position in each row of ``prof`` (N, Kmax), relative to the window start.

    Row n uses its first ``kn[n]`` samples.  The levels either side are the
    means of the first/last PLATEAU samples: per row where ``rowwise`` (an
    unknown background; ``True`` for all rows), else pooled over the job's rows.  Rows whose levels
    differ by less than ``min_contrast`` come back NaN.
    """
    n, kmax = prof.shape
    ar = np.arange(n)
    a_row = 0.5 * (prof[:, 0] + prof[:, 1])
    b_row = 0.5 * (prof[ar, kn - 1] + prof[ar, kn - 2])
    if rowwise is not True:
        cnt = np.maximum(np.bincount(job, minlength=n_jobs), 1)
        a_row = np.where(rowwise, a_row, (np.bincount(job, a_row, n_jobs) / cnt)[job])
        b_row = np.where(rowwise, b_row, (np.bincount(job, b_row, n_jobs) / cnt)[job])
    d = b_row - a_row
    ok = np.abs(d) >= min_contrast
    d = np.where(ok, d, 1.0)
    f = np.minimum(np.maximum((prof - a_row[:, None]) / d[:, None], 0.0), 1.0)
    if kmax > kn.min():
        f[np.arange(kmax)[None, :] >= kn[:, None]] = 0.0
    out = (kn - 0.5) - np.add.reduce(f, axis=1)
    out[~ok] = np.nan
    return out


def median(a: np.ndarray) -> float:
    """Median of a small 1-D array (np.median's overhead is ~10x the work here)."""
    a = np.sort(a)
    n = len(a)
    return float(a[n // 2]) if n % 2 else 0.5 * float(a[n // 2 - 1] + a[n // 2])


def _gather(img: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """img[rows, cols] as float32 with indices clipped into the image (padding samples)."""
    H, W = img.shape[:2]
    return img[np.minimum(rows, H - 1), np.minimum(cols, W - 1)].astype(np.float32)


class JunctionRefiner:
    """Batched subpixel refinement of junction jobs in one frame."""

    def __init__(self, edge_halfwidth_px: int, max_rms_px: float = 1.5):
        self.r_cfg = int(edge_halfwidth_px)
        self.max_rms_px = float(max_rms_px)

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
        # rows in the middle of the colour band; for a silhouette also rows of the black and
        # white bands (the spine is their edge too), which keep the edge visible against a
        # wall of the segment's own colour (plain Python: a dozen numbers)
        nrow = min(12, max(2, int(0.4 * h)))  # spacing >= 1 px
        step = (0.4 * h) / (nrow - 1)
        rows = [round(top0 + 0.3 * h + step * i) for i in range(nrow)]
        wts = [BORDER[pair]] * nrow
        sil = "bg" in pair
        if sil:
            nb = min(6, max(1, int(0.3 * h)))
            f = [i / (nb - 1) for i in range(nb)] if nb > 1 else [0.0]
            rows += [round(top0 - 0.6 * h + 0.4 * h * x) for x in f]
            rows += [round(bot0 + 0.2 * h + 0.4 * h * x) for x in f]
            wts = wts + [_LUM] * (2 * nb)
        keep = [0 <= r < H for r in rows]
        colour = np.array([i < nrow for i, k in enumerate(keep) if k])
        rows = [r for r, k in zip(rows, keep) if k]
        wts = [w for w, k in zip(wts, keep) if k]
        if len(rows) < 2:
            return None
        return dict(u=u0, mid=0.5 * (top0 + bot0), h=h, r=r, rows=rows, wts=wts, sil=sil, colour=colour)

    def _borders(self, img: np.ndarray, setups: list) -> list:
        """Border lines (c0, c1, rms) with u = c0 + c1 v, per setup (None where not found)."""
        H, W = img.shape[:2]
        lines: list = [None] * len(setups)
        active = [j for j, s in enumerate(setups) if s is not None]
        uc = {j: setups[j]["u"] for j in active}
        for _ in range(2):  # the second pass re-centres the window on the first estimate
            todo = []
            for j in active:
                s = setups[j]
                c0 = int(round(uc[j])) - s["r"]
                if c0 < 0 or c0 + 2 * s["r"] + 1 > W:
                    lines[j] = None
                else:
                    todo.append((j, c0))
            if not todo:
                break
            sel = [setups[j] for j, _ in todo]
            gid, rows, kn, c0s, wts, sil = [], [], [], [], [], []
            for g, (s, (_, c0)) in enumerate(zip(sel, todo)):
                m = len(s["rows"])
                gid += [g] * m
                rows += s["rows"]
                kn += [2 * s["r"] + 1] * m
                c0s += [c0] * m
                wts += s["wts"]
                sil += [s["sil"]] * m
            gid, rows, kn, c0s = np.array(gid), np.array(rows), np.array(kn), np.array(c0s)
            wts, sil = np.array(wts, np.float32), np.array(sil)
            kmax = int(kn.max())
            px = _gather(img, rows[:, None], c0s[:, None] + np.arange(kmax)[None, :])
            prof = np.einsum("nkc,nc->nk", px, wts)
            e = _step_edges(prof, kn, gid, sil, np.where(sil, 20.0, 1e-6), len(sel)) + c0s
            # a silhouette's band rows may see another panel's edge (a near edge-on left panel
            # in S3): they count only when they agree with the colour band's edge
            for g, s in enumerate(sel):
                if not s["sil"]:
                    continue
                m = gid == g
                es, col = e[m], s["colour"]
                ec, eb = es[col], es[~col]
                ec, eb = ec[np.isfinite(ec)], eb[np.isfinite(eb)]
                if len(ec) >= 2 and len(eb):
                    if abs(median(ec) - median(eb)) > 0.5:
                        es[~col] = np.nan
                        e[m] = es
            c0, c1, cnt, rms = fit_lines_grouped(rows.astype(np.float64), e, gid, len(sel))
            nxt = []
            for g, (j, _) in enumerate(todo):
                if cnt[g] < 1:
                    lines[j] = None
                    continue
                lines[j] = (float(c0[g]), float(c1[g]), float(rms[g]))
                u_new = lines[j][0] + lines[j][1] * setups[j]["mid"]
                if abs(u_new - uc[j]) >= 0.75:
                    uc[j] = u_new
                    nxt.append(j)
            active = nxt
            if not active:
                break
        return lines

    # ---------------------------------------------------------------- band edges
    def _band_groups(self, job: JunctionJob, line, h: float, H: int, W: int, acc: dict, j: int) -> None:
        """Columns near the border on each side with a known colour, for the top (and bottom) edge.

        Each window is centred on the coarse band row interpolated at its column.
        """
        a_u, b_u = line[0], line[1]
        rv = int(max(2, min(self.r_cfg, 0.35 * h)))
        K = 2 * rv + 1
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
                ub = a_u + b_u * (b if side == "left" else a)
                cols, r0s = [], []
                for i in range(n):
                    c = round(ub + sgn * (2.0 + i * stp))
                    t = min(max((c - s_left) / den, 0.0), 1.0)
                    r0 = round(a + (b - a) * t) - rv
                    if 0 <= c < W and r0 >= 0 and r0 + K <= H:
                        cols.append(c)
                        r0s.append(r0)
                if not cols:
                    continue
                m = len(cols)
                acc["meta"].append((j, gi, ub))
                acc["cols"] += cols
                acc["r0"] += r0s
                acc["rv"] += [rv] * m
                acc["wts"] += [table[colour]] * m
                acc["g"] += [len(acc["meta"]) - 1] * m

    def _band_edges(self, img: np.ndarray, jobs: Sequence[JunctionJob], lines: list, setups: list) -> dict:
        """(v_top, v_bottom) where the band edges meet each job's border line."""
        H, W = img.shape[:2]
        acc: dict = {"meta": [], "cols": [], "r0": [], "rv": [], "wts": [], "g": []}
        for j, (job, line) in enumerate(zip(jobs, lines)):
            if line is not None:
                self._band_groups(job, line, setups[j]["h"], H, W, acc, j)
        res: dict = {}
        if not acc["meta"]:
            return res
        cols, r0, rv, g = np.array(acc["cols"]), np.array(acc["r0"]), np.array(acc["rv"]), np.array(acc["g"])
        wts = np.array(acc["wts"], np.float32)
        kn = 2 * rv + 1
        kmax = int(kn.max())
        ng = len(acc["meta"])
        for _ in range(2):  # the second pass re-centres each window on the first estimate
            px = _gather(img, r0[:, None] + np.arange(kmax)[None, :], cols[:, None])
            prof = np.einsum("nkc,nc->nk", px, wts)
            e = _step_edges(prof, kn, g, True, 8.0, ng) + r0
            ok = np.isfinite(e)
            r1 = np.where(ok, np.rint(np.where(ok, e, 0)).astype(np.intp) - rv, r0)
            r1 = np.minimum(np.maximum(r1, 0), H - kn)
            if np.array_equal(r1, r0):
                break
            r0 = r1
        c0, c1, cnt, _ = fit_lines_grouped(cols.astype(np.float64), e, g, ng)
        for k, (j, gi, ub) in enumerate(acc["meta"]):
            if cnt[k] < 1:
                continue
            a_u, b_u = lines[j][0], lines[j][1]
            v = c0[k] + c1[k] * ub
            v = c0[k] + c1[k] * (a_u + b_u * v)  # one fixed-point step onto the border
            res.setdefault((j, gi), []).append(float(v))
        return res

    # ---------------------------------------------------------------- public
    def refine(self, img: np.ndarray, jobs: Sequence[JunctionJob]) -> list[Optional[VertexFit]]:
        """One VertexFit (raw pixels) or None per job."""
        H = img.shape[0]
        setups = [self._border_setup(job, H) for job in jobs]
        lines = self._borders(img, setups)
        lines = [ln if ln is not None and ln[2] <= self.max_rms_px else None for ln in lines]
        bands = self._band_edges(img, jobs, lines, setups)
        out: list[Optional[VertexFit]] = []
        for j, (job, line) in enumerate(zip(jobs, lines)):
            tops = bands.get((j, 0))
            if line is None or not tops:
                out.append(None)
                continue
            v_top = sum(tops) / len(tops)
            if job.need_bottom:
                bots = bands.get((j, 1))
                if not bots:
                    out.append(None)
                    continue
                v_bot = sum(bots) / len(bots)
            else:
                v_bot = setups[j]["mid"] + 0.5 * setups[j]["h"]  # L and R: only the junction is a feature
            if v_bot - v_top < 2:
                out.append(None)
                continue
            a_u, b_u, rms = line
            out.append(VertexFit(a_u + b_u * v_top, v_top, v_bot, a_u + b_u * v_bot, rms))
        return out

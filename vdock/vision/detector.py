"""The V-marker detector: BGR frame in, features out (benchmark.md).

Two stages:

1. Coarse, at 1/``downsample`` resolution: HSV colour classes, connected
   components of the red and blue segments, each kept only when it has the
   marker's banding (black above, white below).  The colour pair at a
   segment's vertical edge names the vertex, so L and R are never swapped:
   red|blue is B (S3), green|red is L, blue|yellow is R; a blue segment with
   no red to its left is B's silhouette (S1), a red one with no blue to its
   right is B's silhouette (S2).
2. Fine, at full resolution around each vertex: the vertical border line and
   the top and bottom band edges on each side are located to subpixel
   precision by the area method (:mod:`vdock.vision.edges`) and fitted with
   lines; the junction is where the border meets the top edge, dl is the
   border's length.  Points are undistorted to the pinhole model last.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import cv2
import numpy as np

from vdock.config import Config
from vdock.features import Features, Vertex
from vdock.vision.edges import fit_line, fit_lines_grouped, step_positions, step_positions_rowwise

# BGR channel weights of the scalar used across each kind of edge.
_B, _G, _R = (1.0, 0, 0), (0, 1.0, 0), (0, 0, 1.0)
_TOP = {"red": _R, "blue": _B, "green": _G, "yellow": (0, 0.5, 0.5)}  # black -> colour
_BOTTOM = {"red": (0.5, 0.5, 0), "blue": (0, 0.5, 0.5), "green": (0.5, 0, 0.5), "yellow": _B}  # colour -> white
_BORDER = {("red", "blue"): (-1.0, 0, 1.0), ("green", "red"): (0, -1.0, 1.0), ("blue", "yellow"): (-1.0, 0, 1.0),
           ("bg", "blue"): (1.0, 0, -1.0), ("red", "bg"): (-1.0, 0, 1.0)}
_CLASSES = ("red", "yellow", "green", "blue")


@dataclass
class Segment:
    """A coarse colour segment with the marker's banding."""

    colour: str
    x: int  # bbox in full-resolution pixels (left edge of the first column)
    y: int
    w: int
    h: int
    top_l: float  # full-res row of the band top at the segment's left and right columns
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
    v_bottom: float
    u_bottom: float
    rms: float


@dataclass
class Detection:
    """Features (undistorted) plus raw image geometry for drawing."""

    features: Features
    raw: dict = field(default_factory=dict)  # name -> VertexFit in raw pixels
    kind: str = ""  # "pair" (S3), "S1" or "S2" silhouette
    bbox: Optional[tuple[int, int, int, int]] = None  # raw pixels x0, y0, x1, y1 of the marker
    window: Optional[tuple[int, int, int, int]] = None  # search window used (None = full frame)


def _hue_lut(cfg) -> np.ndarray:
    lut = np.zeros(256, np.uint8)
    for i, name in enumerate(_CLASSES, start=1):
        c = getattr(cfg, name)
        lo, hi = int(round(c.hue_lo)), int(round(c.hue_hi))
        idx = np.arange(181)
        sel = (idx >= lo) & (idx <= hi) if lo <= hi else (idx >= lo) | (idx <= hi)
        lut[:181][sel] = i
    return lut


class MarkerDetector:
    def __init__(self, cfg: Config):
        self.cfg = cfg
        self.d = cfg.detector
        self.cam = cfg.camera
        self._lut = _hue_lut(self.d)
        self._K = cfg.camera.matrix()
        self._dist = np.array(cfg.camera.distortion, np.float64)
        self._undistort = cfg.camera.has_distortion()
        self._keep_rb = np.zeros(256, np.uint8)
        self._keep_rb[[1, 4]] = [1, 4]

    # ------------------------------------------------------------------ public
    def detect(self, img: np.ndarray, window: Optional[tuple[int, int, int, int]] = None) -> Detection:
        """Find the marker in ``img`` (BGR uint8); restrict the search to ``window`` if given."""
        if img is None or img.ndim != 3 or img.shape[2] != 3:
            raise ValueError("expected a BGR image")
        H, W = img.shape[:2]
        ds = self.d.downsample
        if window is not None:
            x0, y0, x1, y1 = window
            x0, y0 = max(0, int(x0)) // ds * ds, max(0, int(y0)) // ds * ds
            x1, y1 = min(W, int(x1)), min(H, int(y1))
            x1, y1 = x0 + (x1 - x0) // ds * ds, y0 + (y1 - y0) // ds * ds
            if x1 - x0 < 4 * ds or y1 - y0 < 4 * ds:
                window = None
        if window is None:
            x0, y0, x1, y1 = 0, 0, W // ds * ds, H // ds * ds
        segs, cls = self._coarse(img[y0:y1, x0:x1], x0, y0)
        det = self._assemble(img, segs, cls, (x0, y0))
        det.window = None if window is None else (x0, y0, x1, y1)
        return det

    # ------------------------------------------------------------------ coarse
    def _coarse(self, roi: np.ndarray, ox: int, oy: int) -> tuple[list[Segment], np.ndarray]:
        d = self.d
        ds = d.downsample
        h, w = roi.shape[0] // ds, roi.shape[1] // ds
        small = roi if ds == 1 else cv2.resize(roi, (w, h), interpolation=cv2.INTER_AREA)
        hsv = cv2.cvtColor(small, cv2.COLOR_BGR2HSV)
        hch, sch, vch = cv2.split(hsv)
        cls = cv2.LUT(hch, self._lut)
        ok = cv2.inRange(hsv, (0, d.sat_min, d.val_min), (255, 255, 255))
        cls = cv2.bitwise_and(cls, ok)
        segs: list[Segment] = []
        H, W = vch.shape
        masks = self._banded_runs(cls, sch, vch)
        for cid, name in ((1, "red"), (4, "blue")):
            mask = masks.get(cid)
            if mask is None:
                continue
            contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
            for c in contours:
                x, y, bw, bh = cv2.boundingRect(c)
                # a colour segment: at most ~1.4 times wider than tall face-on
                # (one coarse column is enough: a panel seen near edge-on is a thin strip)
                if bh < 3 or bw * bh < d.min_area_px or bw > 3 * bh + 2:
                    continue
                seg = self._segment(name, mask[y:y + bh, x:x + bw], x, y, bw, bh, ds, ox, oy)
                if seg is not None:
                    segs.append(seg)
        return segs, cls

    def _banded_runs(self, cls: np.ndarray, sch: np.ndarray, vch: np.ndarray) -> dict[int, np.ndarray]:
        """Masks of the red (1) and blue (4) pixels whose vertical run has the marker's banding.

        Per column, a run of one colour class survives when the pixel above it
        is dark (the black band) and the pixel below is bright and grey (the
        white band).  This separates a segment from a wall of the same hue
        behind it: the wall's runs are not bounded by black and white.
        """
        d = self.d
        H, W = cls.shape
        # one row per image column, padded with a zero at both ends (OpenCV does this fast)
        cp = cv2.copyMakeBorder(cv2.transpose(cv2.LUT(cls, self._keep_rb)), 0, 0, 1, 1, cv2.BORDER_CONSTANT, value=0)
        ch = cp[:, 1:] != cp[:, :-1]  # (W, H+1): value changes between rows r-1 and r
        idx = np.flatnonzero(ch)
        out: dict[int, np.ndarray] = {}
        if len(idx) < 2:
            return out
        col, row = np.divmod(idx, H + 1)
        val = cp[col, row + 1]
        same = col[:-1] == col[1:]
        sc, sr, er, v = col[:-1], row[:-1], row[1:], val[:-1]
        ln = er - sr
        k = (ln >= 3).astype(np.intp)  # skip the anti-aliased row next to the run
        ra, rb = sr - 1 - k, er + k
        ok = same & (v > 0) & (ln >= 2) & (ra >= 0) & (rb < H)
        if not ok.any():
            return out
        sc, sr, er, ra, rb, ln, v = sc[ok], sr[ok], er[ok], ra[ok], rb[ok], ln[ok], v[ok]
        vr = vch[(sr + er) // 2, sc].astype(np.float32)
        good = ((vch[ra, sc] < 1.5 * d.black_ratio * vr) & (sch[rb, sc] < d.white_sat_max)
                & (vch[rb, sc] > d.white_ratio * vr))
        for cid in (1, 4):
            g = good & (v == cid)
            if not g.any():
                continue
            lens = ln[g]
            starts = sr[g] * W + sc[g]  # flat index of each run's first pixel (row-major image)
            offs = np.repeat(np.cumsum(lens) - lens, lens)
            flat = np.repeat(starts, lens) + (np.arange(int(lens.sum())) - offs) * W
            m = np.zeros(H * W, np.uint8)
            m[flat] = 255
            out[cid] = m.reshape(H, W)
        return out

    @staticmethod
    def _segment(name, sub, x, y, bw, bh, ds, ox, oy) -> Optional[Segment]:
        """A coarse box -> Segment with the band's top/bottom rows at its two end columns."""
        if cv2.countNonZero(sub) < 0.5 * bw * bh:
            return None
        # band top/bottom near the two ends; one column in, since the end column is often
        # a partly covered (anti-aliased) one
        li, ri = (1, bw - 2) if bw >= 4 else (0, bw - 1)
        lc, rc = sub[:, li], sub[:, ri]
        if not lc.any() or not rc.any():
            return None
        l0, l1 = int(lc.argmax()), bh - 1 - int(lc[::-1].argmax())
        r0, r1 = int(rc.argmax()), bh - 1 - int(rc[::-1].argmax())
        off = (ds - 1) / 2.0  # coarse index -> full-res coordinate of its centre
        return Segment(name, ox + x * ds, oy + y * ds, bw * ds, bh * ds,
                       oy + (y + l0) * ds + off, oy + (y + r0) * ds + off,
                       oy + (y + l1) * ds + off, oy + (y + r1) * ds + off,
                       score=min(1.0, bw * bh / 50.0))

    # ------------------------------------------------------------------ assembly
    def _neighbour(self, cls: np.ndarray, seg: Segment, side: str, cid: int, origin: tuple[int, int]) -> bool:
        """Is the colour class ``cid`` just beside ``seg`` (left or right) at mid-band?"""
        ds = self.d.downsample
        ox, oy = origin
        x0 = (seg.x - ox) // ds
        x1 = (seg.x + seg.w - ox) // ds
        t = int((min(seg.top_l, seg.top_r) - oy) // ds)
        b = int((max(seg.bot_l, seg.bot_r) - oy) // ds)
        yt, yb = t + (b - t) // 4, b - (b - t) // 4 + 1
        # three columns: the one next to the segment is often a mixed colour (green+red
        # anti-aliases to yellow)
        if side == "left":
            xs = slice(max(0, x0 - 3), x0)
        else:
            xs = slice(x1, min(cls.shape[1], x1 + 3))
        patch = cls[max(0, yt):max(0, yb), xs]
        return patch.size > 0 and float(np.mean(patch == cid)) > 0.25

    def _assemble(self, img, segs: list[Segment], cls, origin) -> Detection:
        reds = [s for s in segs if s.colour == "red"]
        blues = [s for s in segs if s.colour == "blue"]
        cands = []  # (score, kind, red, blue)
        for r in reds:
            for b in blues:
                gap = b.left - r.right
                ov = min(r.y + r.h, b.y + b.h) - max(r.y, b.y)
                if -2 * self.d.downsample <= gap <= 2 * self.d.downsample + 1 and ov > 0.4 * min(r.h, b.h):
                    cands.append((r.score + b.score + 2.0, "pair", r, b))
        paired_r = {id(c[2]) for c in cands}
        paired_b = {id(c[3]) for c in cands}
        for b in blues:
            if id(b) not in paired_b:
                bonus = 1.0 if self._neighbour(cls, b, "right", 2, origin) else 0.0
                cands.append((b.score + bonus, "S1", None, b))
        for r in reds:
            if id(r) not in paired_r:
                bonus = 1.0 if self._neighbour(cls, r, "left", 3, origin) else 0.0
                cands.append((r.score + bonus, "S2", r, None))
        cands.sort(key=lambda c: -c[0])
        for _, kind, r, b in cands[:4]:
            det = self._refine_all(img, kind, r, b, cls, origin)
            if det is not None:
                return det
        return Detection(Features.none())

    def _refine_all(self, img, kind, r: Optional[Segment], b: Optional[Segment], cls, origin) -> Optional[Detection]:
        fits: dict[str, VertexFit] = {}
        if kind == "pair":
            fb = self._refine(img, r, b, ("red", "blue"))
        elif kind == "S1":
            fb = self._refine(img, None, b, ("bg", "blue"))
        else:
            fb = self._refine(img, r, None, ("red", "bg"))
        if fb is None or fb.v_bottom - fb.v < self.d.min_dl_px or not self._bands_ok(img, fb, kind):
            return None
        fits["B"] = fb
        if r is not None and self._neighbour(cls, r, "left", 3, origin):
            fl = self._refine(img, None, r, ("green", "red"), need_bottom=False)
            if fl is not None:
                fits["L"] = fl
        if b is not None and self._neighbour(cls, b, "right", 2, origin):
            fr = self._refine(img, b, None, ("blue", "yellow"), need_bottom=False)
            if fr is not None:
                fits["R"] = fr
        segs = [s for s in (r, b) if s is not None]
        bbox = (min(s.x for s in segs), min(s.y for s in segs), max(s.x + s.w for s in segs),
                max(s.y + s.h for s in segs))
        return Detection(self._features(fits), fits, kind, bbox)

    # ------------------------------------------------------------------ fine
    def _bands_ok(self, img: np.ndarray, f: VertexFit, kind: str) -> bool:
        """Full-resolution check of B's banding: a black band at least ~half as tall as the
        border line above it, a white one below, black much darker than white."""
        H, W = img.shape[:2]
        dl = f.v_bottom - f.v
        m = max(1, int(round(0.55 * dl)))
        side = {"pair": 0, "S1": 2, "S2": -2}[kind]
        c = int(round(f.u)) + side + (1 if side == 0 else 0)
        t0, t1 = int(np.floor(f.v)) - 1 - m, int(np.floor(f.v)) - 1
        b0, b1 = int(np.ceil(f.v_bottom)) + 2, int(np.ceil(f.v_bottom)) + 2 + m
        # near the dock the black band leaves the top of the frame: check what is left of it
        t0, b1 = max(0, t0), min(H, b1)
        if not (0 <= c < W) or t1 - t0 < min(3, m) or b1 - b0 < min(3, m):
            return False
        above = img[t0:t1, c].astype(np.float32)
        below = img[b0:b1, c].astype(np.float32)
        va, vb = above.max(axis=1), below.max(axis=1)
        sb = (vb - below.min(axis=1)) / np.maximum(vb, 1.0)
        white = float(np.median(vb))
        return (float(np.median(va)) < 0.3 * white and float(np.median(sb)) * 255 < self.d.white_sat_max
                and white > self.d.val_min)

    def _refine(self, img, left: Optional[Segment], right: Optional[Segment], pair: tuple[str, str],
                need_bottom: bool = True) -> Optional[VertexFit]:
        """Subpixel junction and border bottom of the vertical edge between ``left`` and ``right``.

        ``left`` is the segment whose *right* edge is the border (or None),
        ``right`` the one whose *left* edge is (or None); the colour names in
        ``pair`` tell the scalars (``bg`` for the unknown background).
        """
        H, W = img.shape[:2]
        if left is not None:
            u0, top0, bot0 = left.right, left.top_r, left.bot_r
        else:
            u0, top0, bot0 = right.left, right.top_l, right.bot_l
        if right is not None and left is not None:
            u0 = 0.5 * (left.right + right.left)
            top0, bot0 = 0.5 * (left.top_r + right.top_l), 0.5 * (left.bot_r + right.bot_l)
        h = bot0 - top0
        if h < 3:
            return None
        r_cfg = self.d.edge_halfwidth_px
        widths = [s.w for s in (left, right) if s is not None]
        r = int(max(2, min(r_cfg, min(widths) // 2 - 1)))
        # 1) vertical border: rows in the middle of the colour band; for a silhouette also rows
        #    of the black and white bands (the spine is their edge too), which keep the edge
        #    visible against a wall of the segment's own colour
        wts = np.array(_BORDER[pair], np.float32)
        nrow = min(12, max(2, int(0.4 * h)))  # spacing >= 1 px
        step = (0.4 * h) / (nrow - 1)
        rows = np.round(top0 + 0.3 * h + step * np.arange(nrow)).astype(np.intp)
        sil = "bg" in pair
        if sil:
            nb = min(6, max(1, int(0.3 * h)))
            extra = np.concatenate([np.linspace(top0 - 0.6 * h, top0 - 0.2 * h, nb),
                                    np.linspace(bot0 + 0.2 * h, bot0 + 0.6 * h, nb)])
            extra = np.round(extra).astype(np.intp)
            rows = np.concatenate([rows, extra])
            lum = np.ones(3, np.float32)
            wsel = np.concatenate([np.tile(wts, (nrow, 1)), np.tile(lum, (2 * nb, 1))])
        keep = (rows >= 0) & (rows < H)
        rows = rows[keep]
        line = None
        uc = u0
        for _ in range(2):
            c0 = int(round(uc)) - r
            c1 = c0 + 2 * r + 1
            if c0 < 0 or c1 > W or len(rows) < 2:
                return None
            px = img[rows, c0:c1].astype(np.float32)
            if sil:
                prof = np.einsum("nkc,nc->nk", px, wsel[keep])
                e = step_positions_rowwise(prof, c0)
                colour_rows = np.arange(len(rows)) < int(keep[:nrow].sum())
                if np.isfinite(e[colour_rows]).sum() >= 2 and np.isfinite(e[~colour_rows]).any():
                    # the band rows may see another panel's edge (a near edge-on left panel in
                    # S3): they count only when they agree with the colour band's edge
                    ec, eb = e[colour_rows], e[~colour_rows]
                    mc, mb = np.nanmedian(ec), np.nanmedian(eb)
                    if abs(mc - mb) > 0.5:
                        e = np.where(colour_rows, e, np.nan)
            else:
                e = step_positions(px @ wts, c0)
            line = fit_line(rows.astype(np.float64), e)
            if line is None:
                return None
            uc_new = line[0] + line[1] * (0.5 * (top0 + bot0))
            if abs(uc_new - uc) < 0.75:
                break
            uc = uc_new
        a_u, b_u, rms_u = line
        if rms_u > 1.5:
            return None
        u_at = lambda v: a_u + b_u * v  # noqa: E731
        # 2) top and bottom band edges on each side, evaluated at the border
        v_top, v_bot = self._band_edges(img, left, right, pair, u_at, h, need_bottom)
        if not need_bottom:  # L and R: only the junction is a feature
            v_bot = bot0 if v_top is not None else None
        if v_top is None or v_bot is None or v_bot - v_top < 2:
            return None
        return VertexFit(u_at(v_top), v_top, v_bot, u_at(v_bot), rms_u)

    def _band_edges(self, img, left, right, pair, u_at, h: float, need_bottom: bool = True
                    ) -> tuple[Optional[float], Optional[float]]:
        """Rows where the band's top and bottom edges meet the border line.

        On each side with a known colour, each edge is located in a few columns
        near the border (each window centred on the coarse guess for that
        column); all columns of all four (edge, side) groups go through one
        batched edge location and one grouped line fit, evaluated at the border.
        """
        H, W = img.shape[:2]
        rv = int(max(2, min(self.d.edge_halfwidth_px, 0.35 * h)))
        K = 2 * rv + 1
        all_cols, all_r0, groups, at_u, wsel = [], [], [], [], []
        for side, seg, colour in (("left", left, pair[0]), ("right", right, pair[1])):
            if seg is None or colour == "bg":
                continue
            span = seg.w
            n = int(max(1, min(6, span - 3)))
            off = 2.0 + np.arange(n) * max(1.0, (span - 3) / n)
            for gi, (which, table) in enumerate((("top", _TOP), ("bottom", _BOTTOM))[:2 if need_bottom else 1]):
                a, b = (seg.top_l, seg.top_r) if which == "top" else (seg.bot_l, seg.bot_r)
                ub = u_at(b if side == "left" else a)
                cols = np.round(ub - off if side == "left" else ub + off).astype(int)
                t = (cols - seg.left) / max(1.0, seg.w - 1.0)
                r0 = np.round(a + (b - a) * np.clip(t, 0, 1)).astype(int) - rv
                ok = (cols >= 0) & (cols < W) & (r0 >= 0) & (r0 + K <= H)
                if not ok.any():
                    continue
                g = len(at_u)
                at_u.append((gi, ub))
                all_cols.append(cols[ok])
                all_r0.append(r0[ok])
                wsel.append(table[colour])
                groups.append(np.full(int(ok.sum()), g))
        if not at_u:
            return None, None
        cols = np.concatenate(all_cols)
        r0 = np.concatenate(all_r0)
        g = np.concatenate(groups)
        wts = np.array(wsel, np.float32)[g]
        for _ in range(2):  # the second pass re-centres each window on the first estimate
            rows = r0[:, None] + np.arange(K)[None, :]
            px = img[rows, cols[:, None]].astype(np.float32)  # (N, K, 3)
            prof = np.einsum("nkc,nc->nk", px, wts)
            e = step_positions_rowwise(prof, 0.0, min_contrast=8.0) + r0
            ok = np.isfinite(e)
            r1 = np.where(ok, np.round(np.where(ok, e, 0)).astype(int) - rv, r0)
            r1 = np.clip(r1, 0, H - K)
            if np.array_equal(r1, r0):
                break
            r0 = r1
        c0, c1, cnt = fit_lines_grouped(cols.astype(np.float64), e, g, len(at_u))
        tops, bots = [], []
        for j, (gi, ub) in enumerate(at_u):
            if cnt[j] < 1:
                continue
            v = c0[j] + c1[j] * ub
            v = c0[j] + c1[j] * u_at(v)  # one fixed-point step onto the border
            (tops if gi == 0 else bots).append(v)
        return (sum(tops) / len(tops) if tops else None, sum(bots) / len(bots) if bots else None)

    # ------------------------------------------------------------------ output
    def _features(self, fits: dict[str, VertexFit]) -> Features:
        names = list(fits)
        pts = []
        for n in names:
            f = fits[n]
            pts.append((f.u, f.v))
        pts.append((fits["B"].u_bottom, fits["B"].v_bottom))
        arr = np.array(pts, np.float64).reshape(-1, 1, 2)
        if self._undistort:
            arr = cv2.undistortPoints(arr, self._K, self._dist, P=self._K)
        arr = arr.reshape(-1, 2)
        verts = {k: None for k in ("L", "B", "R")}
        for i, n in enumerate(names):
            verts[n] = Vertex(float(arr[i, 0]), float(arr[i, 1]))
        b_top, b_bot = arr[names.index("B")], arr[-1]
        dl = float(np.hypot(*(b_bot - b_top)))
        return Features(True, verts["L"].u if verts["L"] else None, verts["B"].u,
                        verts["R"].u if verts["R"] else None, dl, verts)

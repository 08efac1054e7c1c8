"""The V-marker detector: BGR frame in, features out (benchmark.md).

Two stages:

1. Coarse, at 1/``downsample`` resolution: HSV colour classes, connected
   components of the red and blue segments, each kept only when it has the
   marker's banding (black above, white below).  The colour pair at a
   segment's vertical edge names the vertex, so L and R are never swapped:
   red|blue is B (S3), green|red is L, blue|yellow is R; a blue segment with
   no red to its left is B's silhouette (S1), a red one with no blue to its
   right is B's silhouette (S2).  A segment that a glossy print's highlight
   cut into pieces (those columns lose the banding) grows back through the
   columns of its own ink.
2. Fine, at full resolution around each vertex: the vertical border line and
   the top and bottom band edges on each side are located to subpixel
   precision by the area method (:mod:`vdock.vision.edges`) and fitted with
   lines; the junction is where the border meets the top edge, dl is the
   border's length.  Points are undistorted to the pinhole model last.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Optional

import cv2
import numpy as np

from vdock.alloc import keep_freed_memory
from vdock.config import Config
from vdock.features import Features, Vertex
from vdock.geometry import distort_normalized
from vdock.vision.blurred_border import (BLUR_MIN_PX, FIT_RMS_MAX, PANEL_OVER_SEGMENT, SILHOUETTE_BLUR_MAX_PX,
                                          blurred_pair, blurred_silhouette)
from vdock.vision.colour_adapt import configured_ranges, lut_of
from vdock.vision.junctions import JunctionJob, JunctionRefiner, Segment, VertexFit, seeds_from_fits, shifted
from vdock.vision.kernels import (band_class, band_steps, banded_runs, class_beside, colour_beside, column_band_class,
                                  closed_class_mask, columns_class, grow_piece, levels_of,
                                  segment_boxes, warm_up)

_CLASSES = ("red", "yellow", "green", "blue")
_SAT_MIN = 5  # norm_sat_min's place in MarkerDetector._model (the kernels' argument order)
# the narrowest strip of the other panel beside a silhouette whose far border is reported as its
# vertex (ideal colours, seed 4 view 10: a 0.6-px strip beside an S2 whose blue panel the truth
# has edge-on, without R, and so a swap)
HIDDEN_VERTEX_MIN_PX = 1.0


@dataclass
class Detection:
    """Features (undistorted) plus raw image geometry for drawing."""

    features: Features
    raw: dict = field(default_factory=dict)  # name -> VertexFit in raw pixels
    kind: str = ""  # "pair" (S3), "S1" or "S2" silhouette
    bbox: Optional[tuple[int, int, int, int]] = None  # raw pixels x0, y0, x1, y1 of the marker
    window: Optional[tuple[int, int, int, int]] = None  # search window used (None = full frame)
    segments: Optional[tuple] = None  # (red, blue) Segments the fits were refined from
    tracked: bool = False  # refined from the previous frame's seeds, without a coarse search
    edge_on: bool = False  # a silhouette let through as a panel seen edge-on (its spine was checked)
    # with ``explain``: one line per candidate the detector judged, naming the stage that
    # rejected it (or "accepted"), and the coarse colour-class counts
    explain: Optional[list] = None

    @property
    def seeds(self) -> Optional[tuple]:
        """(red, blue) Segments moved onto the refined borders: the next frame's start (tracking)."""
        if self.segments is None or "B" not in self.raw:
            return None
        return seeds_from_fits(self.kind, self.segments[0], self.segments[1], self.raw)


def _hue_lut(cfg) -> np.ndarray:
    """The class (1-4, 0 none) of each OpenCV hue 0-180 under the configured hue ranges."""
    return lut_of(configured_ranges(cfg))


def _finite(v) -> bool:
    """A finite real number (an int too large for a float is none)."""
    try:
        return not isinstance(v, (bool, np.bool_)) and math.isfinite(v)
    except (TypeError, OverflowError):
        return False


def _bgr(img) -> np.ndarray:
    """``img`` as the kernels take it: a C-ordered H x W x 3 uint8 array (a cropped view would
    compile them anew for its layout in the first frame: 4.9 s, 46 ms from the disk cache), or a
    ValueError saying what it was (any other type would compile them for it, then fail)."""
    if not isinstance(img, np.ndarray) or img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        got = (f"{img.dtype} array of shape {img.shape}" if isinstance(img, np.ndarray) else type(img).__name__)
        raise ValueError(f"expected a BGR image (H x W x 3, uint8), got {got}")
    return np.ascontiguousarray(img)


def _mids(names: list, res: list) -> dict:
    """Each found vertex's border at its mid-row (the mean of its ends), by name."""
    return {n: 0.5 * (f.u + f.u_bottom) for n, f in zip(names, res) if f is not None}


def _moved(names: list, res: list, mid: dict, new: dict) -> list:
    """The fits with each border named in ``new`` moved sideways onto it (at its mid-row); a
    name missing there, or NaN (out of the model's window), keeps its fit."""
    return [f if f is None or math.isnan(new.get(n, math.nan)) else
            replace(f, u=f.u + new[n] - mid[n], u_bottom=f.u_bottom + new[n] - mid[n])
            for n, f in zip(names, res)]


class MarkerDetector:
    def __init__(self, cfg: Config):
        self.cfg = cfg
        self.d = cfg.detector
        self.cam = cfg.camera
        self._lut = _hue_lut(self.d)
        self._why: Optional[list] = None
        self.last_masks = None
        d = self.d
        # the colour model's parameters, in the kernels' order (chroma_min and run_jump first)
        self._model = (float(d.chroma_min), float(d.run_jump), float(d.black_ratio), float(d.black_white_ratio),
                       float(d.white_ratio), float(d.norm_sat_min), float(d.white_sat_max),
                       float(d.white_cast_sat_max))
        self._K = cfg.camera.matrix()
        self._dist = np.array(cfg.camera.distortion, np.float64)
        self._undistort = cfg.camera.has_distortion()
        warm_up()  # load the compiled kernels now, not in the first frame
        keep_freed_memory()  # a frame's few 230 KB arrays: no page faults for each new frame
        # a strip (a panel seen edge-on) is two coarse columns wide at most (_strip); refined
        # seeds are fractional, hence the half pixel
        self._strip_max_px = 2 * self.d.downsample + 0.5
        self._refiner = JunctionRefiner(self.d.edge_halfwidth_px, border_slope_sd=self.d.border_slope_sd,
                                        vertical_slope=self._vertical_slope if self._undistort else None,
                                        response=cfg.camera.response, strip_max_px=self._strip_max_px)

    def _vertical_slope(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """du/dv at raw pixels (u, v) of the distorted image of a vertical line (lens model)."""
        pts = np.stack([u, v], axis=1).reshape(-1, 1, 2).astype(np.float64)
        xy = cv2.undistortPoints(pts, self._K, self._dist).reshape(-1, 2)
        eps = 1e-3
        x, y = np.repeat(xy[:, 0], 2), np.repeat(xy[:, 1], 2) + np.tile([-eps, eps], len(xy))
        xd, yd = distort_normalized(x, y, list(self._dist))
        ud, vd = self._K[0, 0] * xd, self._K[1, 1] * yd
        return (ud[1::2] - ud[::2]) / (vd[1::2] - vd[::2])

    def set_colour_classes(self, lut: Optional[np.ndarray] = None, norm_sat_min: Optional[float] = None) -> None:
        """Classify with ``lut`` (class of each OpenCV hue) and ``norm_sat_min`` from now on
        (online adaptation, vision/colour_adapt.py); None: the configured ones."""
        self._lut = _hue_lut(self.d) if lut is None else lut
        m = list(self._model)
        m[_SAT_MIN] = float(self.d.norm_sat_min if norm_sat_min is None else norm_sat_min)
        self._model = tuple(m)

    # ------------------------------------------------------------------ public
    def detect(self, img: np.ndarray, window: Optional[tuple[int, int, int, int]] = None,
               explain: bool = False) -> Detection:
        """Find the marker in ``img`` (BGR uint8); restrict the search to ``window`` if given.

        ``explain``: record why each candidate was rejected (``Detection.explain``) and keep the
        coarse class images (``last_masks``) for ``vdock detect --explain``."""
        img = _bgr(img)
        if window is not None:
            window = tuple(window)
            if len(window) != 4 or not all(map(_finite, window)):
                raise ValueError(f"window must be four finite numbers (x0, y0, x1, y1), got {window!r}")
        self._why = [] if explain else None
        H, W = img.shape[:2]
        ds = self.d.downsample
        if H < 8 * ds or W < 8 * ds:  # too small to hold the marker's bands: nothing to find
            self._why = None
            if explain:  # this image's (empty) classes, never the previous image's
                self.last_masks = (img.copy(), np.zeros((H, W), np.uint8))
            return Detection(Features.none(), explain=["image too small to search"] if explain else None)
        if window is not None:
            x0, y0, x1, y1 = window
            x0, y0 = max(0, int(x0)) // ds * ds, max(0, int(y0)) // ds * ds
            x1, y1 = min(W, int(x1)), min(H, int(y1))
            x1, y1 = x0 + (x1 - x0) // ds * ds, y0 + (y1 - y0) // ds * ds
            if x1 - x0 < 4 * ds or y1 - y0 < 4 * ds:
                window = None
        if window is None:
            x0, y0, x1, y1 = 0, 0, W // ds * ds, H // ds * ds
        segs, cls, lab = self._coarse(img[y0:y1, x0:x1], x0, y0)
        det = self._assemble(img, segs, cls, lab, (x0, y0))
        det.window = None if window is None else (x0, y0, x1, y1)
        if explain:
            counts = {n: int(np.count_nonzero(lab == i)) for i, n in enumerate(_CLASSES, start=1)}
            self._why.insert(0, "coarse pixels with the banding: " + ", ".join(f"{k} {v}" for k, v in counts.items())
                             + f"; {sum(s.colour == 'red' for s in segs)} red and "
                               f"{sum(s.colour == 'blue' for s in segs)} blue segments")
            if not segs:
                self._why.append("no red or blue segment with a black band above and a white band below")
            det.explain = self._why
            self.last_masks = (cls, lab)
            self._why = None
        return det

    def _note(self, line: str) -> None:
        """An explain line (explain mode only)."""
        if self._why is not None:
            self._why.append(line)

    def _reject(self, kind: str, r: Optional[Segment], b: Optional[Segment], stage: str) -> None:
        """Note why a candidate failed (explain mode only)."""
        if self._why is not None:
            seg = r if r is not None else b
            self._note(f"{kind} candidate at x={seg.x:.0f}..{seg.x + seg.w:.0f}, y={seg.y:.0f}..{seg.y + seg.h:.0f}: "
                       f"{stage}")

    # ------------------------------------------------------------------ coarse
    def _coarse(self, roi: np.ndarray, ox: int, oy: int) -> tuple[list[Segment], np.ndarray, np.ndarray]:
        """Segments, the coarse image and the classes of its pixels that have the banding."""
        d = self.d
        ds = d.downsample
        h, w = roi.shape[0] // ds, roi.shape[1] // ds
        # (a window's rows are strided: OpenCV's area resize takes 29 us on such a view of a tracked
        # window, 11 us on a contiguous copy, which costs a few)
        small = roi if ds == 1 else cv2.resize(np.ascontiguousarray(roi), (w, h), interpolation=cv2.INTER_AREA)
        small = np.ascontiguousarray(small)
        segs: list[Segment] = []
        # per column, a run of one colour counts when the pixel above it is the marker's black
        # and the pixel below its white (vision/kernels.band_class): this separates a segment
        # from a wall of its hue behind it, whose runs are not bounded by black and white, and
        # classifies it against its own bands, whatever the light
        lab, kref, wref = banded_runs(small, self._lut, *self._model)
        for cid, name in ((1, "red"), (4, "blue")):
            # a column lost to noise must not cut a segment in two (a piece's edge is no border)
            mask, count = closed_class_mask(lab, cid)
            if not count:
                continue
            contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
            if not contours:
                continue
            boxes = np.array([cv2.boundingRect(c) for c in contours], np.int64)
            for x, y, bw, bh, l0, l1, r0, r1 in segment_boxes(mask, boxes, d.min_area_px).tolist():
                seg = self._segment(name, x, y, bw, bh, (l0, l1, r0, r1), ds, ox, oy)
                seg.coarse = (x, y, bw, bh, cid)
                segs.append(seg)
        return self._whole_panels(segs, small, lab, kref, wref, ox, oy), small, lab

    def _whole_panels(self, segs: list[Segment], small: np.ndarray, lab: np.ndarray, kref: np.ndarray,
                      wref: np.ndarray, ox: int, oy: int) -> list[Segment]:
        """The segments grown sideways through the columns of their panel that lost the banding
        (:func:`vdock.vision.kernels.grow_piece`: a glossy print's highlight), and the pieces
        of one panel that then overlap joined into one.  A piece's edge beside a highlight is
        no border: taken for B, it put B inside the panel, 10-120 px off (13 of the 19 real-light
        views of seeds 0-5 whose B was over 10 px off).  Each segment's black and white
        references (the medians of ``kref`` and ``wref`` over its pixels) are taken here too."""
        ds = self.d.downsample
        grown = []
        for seg in segs:
            x, y, bw, bh, cid = seg.coarse
            x0, x1, *rows = grow_piece(small, lab, kref, wref, x, y, bw, bh, cid, self._lut,
                                       self._model[_SAT_MIN]).tolist()
            if x0 < 0:
                grown.append(seg)
                continue
            seg.kref, seg.wref = tuple(rows[4:7]), tuple(rows[7:])  # (what _refs would find)
            x0, x1, rows = int(x0), int(x1), [int(r) for r in rows[:4]]
            if x0 == x and x1 == x + bw:
                grown.append(seg)
                continue
            g = replace(seg)
            for end, (t, b) in zip("lr", (rows[:2], rows[2:])):
                if t < 0:
                    continue
                # the band's rows at the new end, where they agree with the piece's end (else the
                # piece's: the highlight lies there too)
                top, bot = oy + t * ds - 0.5, oy + b * ds + ds - 0.5
                tol = max(ds, 0.2 * bh * ds)
                if abs(top - getattr(seg, "top_" + end)) <= tol and abs(bot - getattr(seg, "bot_" + end)) <= tol:
                    setattr(g, "top_" + end, top)
                    setattr(g, "bot_" + end, bot)
            g.x, g.w = ox + x0 * ds, (x1 - x0) * ds
            if self._why is not None:
                self._why.append(f"{seg.colour} segment at x={seg.x:.0f}..{seg.x + seg.w:.0f} grown to "
                                 f"x={g.x:.0f}..{g.x + g.w:.0f} through columns of its ink without the banding "
                                 "(a highlight on the print?)")
            grown.append(g)
        if len(grown) < 2:
            return grown
        out: list[Segment] = []
        for seg in sorted(grown, key=lambda s: (s.colour, s.x)):
            last = out[-1] if out else None
            if (last is not None and last.colour == seg.colour and seg.x <= last.x + last.w
                    and min(last.y + last.h, seg.y + seg.h) - max(last.y, seg.y) > 0.5 * min(last.h, seg.h)):
                out[-1] = self._joined(last, seg)
            else:
                out.append(seg)
        return out

    def _joined(self, a: Segment, b: Segment) -> Segment:
        """One segment of two overlapping pieces of a panel (``a`` starts left of ``b``)."""
        ds = self.d.downsample
        right = b if b.x + b.w > a.x + a.w else a
        y = min(a.y, b.y)
        j = replace(a if a.w * a.h >= b.w * b.h else b, x=a.x, y=y, w=right.x + right.w - a.x,
                    h=max(a.y + a.h, b.y + b.h) - y, top_l=a.top_l, bot_l=a.bot_l, top_r=right.top_r,
                    bot_r=right.bot_r)
        j.score = min(1.0, (j.w / ds) * (j.h / ds) / 50.0)
        return j

    @staticmethod
    def _refs(seg: Segment) -> Optional[tuple]:
        """``seg``'s black and white references (BGR): the medians of those its coarse pixels
        were judged against (:meth:`_whole_panels`); None for a segment without them (moved
        seeds of a tracked detection)."""
        return None if seg.kref is None else (seg.kref, seg.wref)

    @staticmethod
    def _segment(name: str, x: int, y: int, bw: int, bh: int, rows: tuple, ds: int, ox: int, oy: int) -> Segment:
        """A coarse box (:func:`vdock.vision.kernels.segment_boxes`) -> Segment, with the band's top
        and bottom rows at its two ends from ``rows`` (the first and last rows of the colour at
        its left end, then its right end, relative to the box's top)."""
        l0, l1, r0, r1 = rows
        # the band's top edge lies within a coarse row of the top boundary of the first coarse
        # row in the mask (that row is more than half covered, the one above less), the bottom
        # edge likewise of the bottom boundary of the last
        t, b = -0.5, ds - 0.5
        return Segment(name, ox + x * ds, oy + y * ds, bw * ds, bh * ds,
                       oy + (y + l0) * ds + t, oy + (y + r0) * ds + t,
                       oy + (y + l1) * ds + b, oy + (y + r1) * ds + b,
                       score=min(1.0, bw * bh / 50.0))

    # ------------------------------------------------------------------ assembly
    def _mid_band(self, seg: Segment, origin: tuple[int, int]) -> tuple:
        """``seg`` in the coarse image: its first and past-last columns, the rows of the middle
        half of its band, and the band's top and bottom rows."""
        ds = self.d.downsample
        ox, oy = origin
        t = int((min(seg.top_l, seg.top_r) - oy) // ds)
        b = int((max(seg.bot_l, seg.bot_r) - oy) // ds)
        return (seg.x - ox) // ds, (seg.x + seg.w - ox) // ds, t + (b - t) // 4, b - (b - t) // 4 + 1, t, b

    def _neighbour(self, lab: np.ndarray, seg: Segment, side: str, cid: int, origin: tuple[int, int],
                   columns: slice = slice(0, 3)) -> bool:
        """Is colour class ``cid`` just beside ``seg`` (left or right) at mid-band, in the
        ``columns`` counted outwards from it?  ``lab`` is the coarse class image (2-D), or the
        coarse image itself (3-D), whose pixels are then classified against the segment's own
        black and white references."""
        x0, x1, yt, yb, t, b = self._mid_band(seg, origin)
        # three columns: the one next to the segment is often a mixed colour (green+red
        # anti-aliases to yellow); as many columns as half the band is tall (up to 8), since a
        # horizontal motion blur mixes a wider stretch (blue and yellow blur to a green or a
        # grey), and one of them mostly of the colour is enough; in the class image too (the
        # banding of a silhouette's other colour may start past the mixed columns)
        wide = columns == slice(0, 3)
        if wide:
            columns = slice(0, int(max(5, min(8, (b - t) // 2))))
        H, W = lab.shape[:2]
        if side == "left":
            c0, c1 = min(W, max(0, x0 - columns.stop)), min(W, max(0, x0 - columns.start))
        else:
            c0, c1 = min(W, x1 + columns.start), min(W, x1 + columns.stop)
        y0, y1 = min(H, max(0, yt)), min(H, max(0, yb))
        if y1 <= y0 or c1 <= c0:
            return False
        if lab.ndim == 2:
            return class_beside(lab, y0, y1, c0, c1, cid, side == "right", wide)
        refs = self._refs(seg)
        if refs is None:
            return False
        return colour_beside(lab, y0, y1, c0, c1, cid, side == "right", wide, np.array(refs[0], np.float64),
                             np.array(refs[1], np.float64), self._lut, self._model[_SAT_MIN])

    def _assemble(self, img, segs: list[Segment], cls, lab, origin) -> Detection:
        reds = [s for s in segs if s.colour == "red"]
        blues = [s for s in segs if s.colour == "blue"]
        cands = []  # (score, kind, red, blue)
        for r in reds:
            for b in blues:
                gap = b.left - r.right
                ov = min(r.y + r.h, b.y + b.h) - max(r.y, b.y)
                # the spine between them; a horizontal motion blur mixes red and blue into a purple
                # of neither class, as wide as the blur, which the band height bounds.  A box may
                # reach 3 coarse columns into the other: a red pixel or two in the black band
                # over the blue, joined to the red by the row closing (seed 2 view 218: S1, L lost)
                if -3 * self.d.downsample <= gap <= 2 * self.d.downsample + 1 + 0.6 * min(r.h, b.h) \
                        and ov > 0.4 * min(r.h, b.h):
                    cands.append((r.score + b.score + 2.0, "pair", r, b))
        paired_r = {id(c[2]) for c in cands}
        paired_b = {id(c[3]) for c in cands}
        for b in blues:
            if id(b) not in paired_b:
                bonus = 1.0 if self._neighbour(lab, b, "right", 2, origin) else 0.0
                cands.append((b.score + bonus, "S1", None, b))
        for r in reds:
            if id(r) not in paired_r:
                bonus = 1.0 if self._neighbour(lab, r, "left", 3, origin) else 0.0
                cands.append((r.score + bonus, "S2", r, None))
        # equal standing: the larger segment first (a pair by its two)
        cands.sort(key=lambda c: (-c[0], -sum(s.w * s.h for s in c[2:] if s is not None)))
        for _, kind, r, b in cands[:4]:
            det = self._refine_all(img, kind, r, b, cls, lab, origin)
            if det is not None:
                return self._edge_on_blue(img, det, r) if kind == "S2" else det
        # a segment "paired" with a clutter blob of the other colour beside it (a red disc
        # touching an S1 blue) is still a silhouette candidate once its pairs have failed
        late = [(b.score, "S1", None, b) for b in blues if id(b) in paired_b]
        late += [(r.score, "S2", r, None) for r in reds if id(r) in paired_r]
        late.sort(key=lambda c: -c[0])
        for _, kind, r, b in late[:2]:
            det = self._refine_all(img, kind, r, b, cls, lab, origin)
            if det is not None:
                return self._edge_on_blue(img, det, r) if kind == "S2" else det
        return Detection(Features.none())

    def _refine_all(self, img, kind, r: Optional[Segment], b: Optional[Segment], cls, lab,
                    origin) -> Optional[Detection]:
        """B of one candidate and, with their neighbour colours in place, L and R, in one batch.

        A silhouette's other colour must have the banding too (``lab``) unless it is a sliver
        (not in the fourth coarse column out): the black and white bands run over both segments
        of a panel, so a wide yellow (green) box beside a blue (red) one, without them, is
        clutter."""
        # the other colour beside a segment, judged against the segment's bands, or, beside a
        # pair, against its own (glare on one part of the black band must not hide it; beside a
        # silhouette that let a clutter line with a yellow box near it pass for an S1)
        pair = kind == "pair"
        want_l = r is not None and (self._neighbour(cls, r, "left", 3, origin)
                                    or (pair and self._neighbour(lab, r, "left", 3, origin)))
        want_r = b is not None and (self._neighbour(cls, b, "right", 2, origin)
                                    or (pair and self._neighbour(lab, b, "right", 2, origin)))
        if kind != "pair":
            seg, side, cid = (r, "left", 3) if kind == "S2" else (b, "right", 2)
            # (near the dock the black band leaves the top of the frame: no banding to judge)
            want = want_l if kind == "S2" else want_r
            banded = want and (seg.y <= 2 * self.d.downsample or self._neighbour(lab, seg, side, cid, origin))
            # is the other colour in the 3rd (4th) coarse column out, wider than a 2 (3) column sliver?
            in3, in4 = (self._neighbour(cls, seg, side, cid, origin, columns=slice(n, n + 1)) for n in (2, 3))
            other = banded or (want and not in3)
            # a sliver of up to 3 columns needs no banding either when the far panel's grey back
            # lies beyond it: seen from behind that panel, its back hides the rest of the other
            # colour and cuts its bands as short
            hidden = want and not in4 and self._back_beyond(cls, seg, side, origin)
            # without its panel's other colour beside it (an ink that the light makes as dark as
            # the black band is not classified), a silhouette's bands must end at its border and
            # have the marker's heights (_refine_candidate)
            lone = not self._silhouette_plausible(img, kind, seg, other or hidden)
            edge_on = not other and self._strip(seg)
            if edge_on and self._out_of_order(lab, seg, kind, origin):
                self._reject(kind, r, b, "edge-on strip with the other panel's colours on the wrong side of it (a blend "
                                         "at their border)")
                return None
            # plausible only because its other colour would lie out of the frame
            at_frame_edge = not (lone or other or hidden or self._strip(seg))
            # with its other colour beside it, their border must be found (L or R)
            partner_beside = want and not edge_on
        else:
            edge_on = lone = at_frame_edge = partner_beside = False
        # a panel's red (blue) always ends at its green (yellow): L (R) is refined at the segment's
        # outer end whenever that is in the frame, whether or not the coarse classes took the
        # other colour there (a far, desaturated green often has no coarse pixel of its class)
        ds, W = self.d.downsample, img.shape[1]
        try_l = want_l or (r is not None and r.x > ds)
        try_r = want_r or (b is not None and b.x + b.w < W - ds)
        return self._refine_candidate(img, kind, r, b, want_l, want_r, edge_on, lone, at_frame_edge, partner_beside,
                                      try_l, try_r)

    def _out_of_order(self, lab: np.ndarray, seg: Segment, kind: str, origin: tuple[int, int]) -> bool:
        """Are the other panel's colours, with the banding (``lab``), on the wrong side of ``seg``,
        a strip taken for one panel seen edge-on?  The marker's colours run green, red, blue,
        yellow, and a panel is seen edge-on either from far to its side, the other panel hidden
        behind it (background beyond B), or at the edge of the wedge, the other panel facing
        the camera beside it (its blue, or red, next to B).  So a red strip has no blue left of
        it, nor yellow right of it, and a blue strip no green left of it.  Where they are, the
        strip is a blend of two colours at their border: blue and yellow blur to a red at R.
        (So a red right of a blue strip is no sign: it is that blend beside a true one.)  Real
        light, seeds 0-9: 4 of the 32 edge-on detections had them, all 9-83 px from B; seeds
        10-13, not looked at before: 3, all 11-12 px from B."""
        if kind == "S2":
            return (self._neighbour(lab, seg, "left", 4, origin, columns=slice(0, 2))
                    or self._neighbour(lab, seg, "right", 2, origin, columns=slice(0, 2)))
        return self._neighbour(lab, seg, "left", 3, origin, columns=slice(0, 2))

    def _strip_columns_out_of_order(self, img: np.ndarray, fb: VertexFit, kind: str, seg: Segment) -> bool:
        """:meth:`_out_of_order` judged in the full-resolution columns with B's banding
        (:meth:`_band_class_at`), where the coarse classes lose a sliver of one or two columns,
        and the strip's own columns, which must be of its colour (red for an S2, blue for an
        S1) as often as of any other: a red strip with blue banded in the 3 columns left of it
        or yellow in the 3 right of it, or a blue strip with green left of it, is a blend at a
        border of two other colours; and one whose colour runs on over all 3 columns past B
        (right of an S2's red, left of an S1's blue; from the second column past B's, a blur's
        ramp) has B inside its panel.  Real light: it rejected 7 of the 43 edge-on detections
        of seeds 6-17, each with B 3.6-534 px off (one an L/R swap), and 1 of the 34 of seeds
        18-29 (17 px off); on seeds 0-5 (11) and under ideal colours (3), none."""
        own, n = (1 if kind == "S2" else 4), 3
        x0, x1 = int(math.floor(seg.x)), int(math.ceil(seg.x + seg.w))
        cls = [self._band_class_at(img, fb, c, 0.0, 0.0) for c in range(x0 - n, x1 + n)]
        left, mid, right = cls[:n], cls[n:-n], cls[-n:]
        if own not in mid or max(mid.count(k) for k in (1, 2, 3, 4)) > mid.count(own):
            return True
        if (4 in left or 2 in right) if kind == "S2" else 3 in left:
            return True
        # past B: the columns beyond the one B lies in and the next (a blur's ramp)
        cb = int(math.floor(0.5 * (fb.u + fb.u_bottom) + 0.5))
        past = range(cb + 2, cb + 2 + n) if kind == "S2" else range(cb - 1 - n, cb - 1)
        return all(self._band_class_at(img, fb, c, 0.0, 0.0) == own for c in past)

    def _columns_class(self, img: np.ndarray, seg: Segment, rows: tuple[int, int], c0: int, c1: int) -> np.ndarray:
        """The class (0-4) of each column c0..c1-1's median colour over ``rows`` of the colour
        band, against ``seg``'s black and white references (the same bands run on)."""
        return columns_class(img, rows[0], rows[1], c0, c1, np.array(seg.kref, np.float64),
                             np.array(seg.wref, np.float64), self._lut, *self._model[2:])

    def _edge_on_blue(self, img: np.ndarray, det: Detection, r: Segment) -> Detection:
        """An S2 whose blue panel is seen nearly edge-on: a strip of blue a few pixels wide
        beside the red, then the yellow, which the half-resolution search does not segment
        (35 of the 43 real-light views with B found and a visible R missed, seeds 0-5).

        Judged column by column at full resolution in the red's colour band, against the red's
        bands: blue columns right of B and then yellow make the view a pair, refined with that
        strip as its blue; yellow right of B with the blue strip left of it means B was taken at
        R (the blue|yellow edge, 2-4 px off), and the pair's R must then be where that B was.
        The pair replaces the S2 only with R found."""
        fb = det.raw.get("B")
        if fb is None or r.kref is None:
            return det
        h = fb.v_bottom - fb.v
        H, W = img.shape[:2]
        rows = (max(0, int(round(fb.v + 0.3 * h))), min(H, int(round(fb.v + 0.7 * h)) + 1))
        reach = int(max(6.0, 1.2 * h))
        if rows[1] - rows[0] < 2 or not reach <= fb.u <= W - 1 - reach:
            return det
        c0 = int(math.floor(fb.u)) - 1
        after = self._columns_class(img, r, rows, c0, c0 + reach + 2)
        # (B's column and one beside it: where B falls within its pixel decides which)
        if after[1] == 2 and (after[0] == 2 or after[2] == 2):  # yellow from B on: B was at R
            c1 = int(math.floor(fb.u))
            before = self._columns_class(img, r, rows, c1 - reach, c1 + 1)
            j = len(before) - 1
            while j >= len(before) - 3 and before[j] != 4:
                j -= 1
            if before[j] != 4:
                return det
            i = j
            while i >= 0 and before[i] == 4:
                i -= 1
            if i < 1 or not (before[i] == 1 or (before[i] == 0 and before[i - 1] == 1)):
                return det  # red, or one mixed column and red, left of the strip
            bx = c1 - reach + i + 1
            if bx - r.x < 3:
                return det
            red, bw, at_r = replace(r, w=float(bx - r.x)), float(max(2, j - i)), fb.u
        else:  # blue from within two columns of B, then yellow (up to two mixed columns between: a JPEG's chroma)
            i = next((n for n in range(4) if after[n] == 4), None)
            if i is None:
                return det
            j = i
            while j < len(after) and after[j] == 4:
                j += 1
            m = j
            while m < min(len(after), j + 2) and after[m] not in (2, 4):
                m += 1
            if m >= len(after) or after[m] != 2 or (m + 1 < len(after) and after[m + 1] == 4):
                return det
            red, bx, bw, at_r = r, c0 + i, float(max(2, j - i)), None
        blue = Segment("blue", float(bx), r.y, bw, r.h, r.top_r, r.top_r, r.bot_r, r.bot_r, 0.0, r.kref, r.wref)
        self._note(f"S2 at x={r.x:.0f}..{r.x + r.w:.0f}: a blue strip at x={bx:.0f}..{bx + bw:.0f} and yellow beside it "
             "(its blue panel nearly edge-on?): tried as a pair")
        pair = self._refine_candidate(img, "pair", red, blue, True, True, False)
        if pair is None or "R" not in pair.raw:
            self._note("the S2 kept: " + ("the pair is refined without R" if pair is not None else "no pair"))
            return det
        if at_r is not None and abs(pair.raw["R"].u - at_r) > max(2.0, 0.25 * h):
            self._note(f"the S2 kept: the pair's R is {abs(pair.raw['R'].u - at_r):.1f} px from the S2's B")
            return det
        return pair

    def _refine_candidate(self, img, kind: str, r: Optional[Segment], b: Optional[Segment], want_l: bool,
                          want_r: bool, edge_on: bool, lone: bool = False, at_frame_edge: bool = False,
                          partner_beside: bool = False, try_l: Optional[bool] = None,
                          try_r: Optional[bool] = None) -> Optional[Detection]:
        """``want_l`` / ``want_r``: the other colour was seen beside the segment (the evidence
        the rules below judge); ``try_l`` / ``try_r`` (default: the same): refine L / R."""
        b_pair = {"pair": ("red", "blue"), "S1": ("bg", "blue"), "S2": ("red", "bg")}[kind]
        jobs = [JunctionJob(r if kind != "S1" else None, b if kind != "S2" else None, b_pair)]
        names = ["B"]
        if want_l if try_l is None else try_l:
            jobs.append(JunctionJob(None, r, ("green", "red"), need_bottom=False))
            names.append("L")
        if want_r if try_r is None else try_r:
            jobs.append(JunctionJob(b, None, ("blue", "yellow"), need_bottom=False))
            names.append("R")
        res = self._refiner.refine(img, jobs)
        if kind == "pair":
            res = self._ends_one_column_out(img, jobs, res)
        seen = {"L": want_l, "R": want_r}  # a vertex found where its colour was seen counts for the rules
        fb = res[0]
        if fb is None:
            self._reject(kind, r, b, "no subpixel border and band edges (junction refinement)")
            return None
        bands = None  # a silhouette's band colours and blur from its model, where that explains them
        if kind == "pair":
            res = self._blurred_pair(img, r, b, names, res)
        elif not edge_on:
            res, bands = self._modelled_silhouette(img, kind, r if kind == "S2" else b, names, res)
        fb = res[0]
        if fb.v_bottom - fb.v < self.d.min_dl_px:
            self._reject(kind, r, b, f"border line {fb.v_bottom - fb.v:.1f} px < detector.min_dl_px")
            return None
        if not (self._bands_ok(img, fb, kind, b, b if kind == "S1" else r if kind == "S2" else None, r)
                or self._model_bands_ok(kind, fb, bands)):
            self._reject(kind, r, b, "full-resolution bands: no black above or no white below B (colour model)")
            return None
        if kind == "pair" and not any(f is not None for n, f in zip(names[1:], res[1:]) if seen[n]) \
                and r.x > self.d.downsample \
                and b.x + b.w < img.shape[1] - self.d.downsample:
            # a pair shows its green or its yellow, with their border, unless that side is out of the
            # frame (near the dock): all 864 true pair detections of 3600 views did; a red strip at the
            # edge of a large blue box, 388 px from the marker, showed neither
            self._reject(kind, r, b, "pair with neither its green (L) nor its yellow (R) found, both sides in the frame")
            return None
        partner = {"S1": "R", "S2": "L"}.get(kind)
        if partner_beside and res[names.index(partner)] is None:
            # the other colour beside a silhouette is its panel's when their border is found (in
            # 957 of 960 true silhouettes with it under real light); without it, the silhouette is
            # judged as one without its other colour: a clutter box of that colour beside a blob
            # has no such border with it, and made a navy triangle under a black disc a false B
            lone = True
            self._reject(kind, r, b, "its " + ("green" if kind == "S2" else "yellow") + " has no subpixel border with it ("
                         + partner + "): judged as a silhouette without it")
        if at_frame_edge and (fb.colour_rows < 2 or (fb.black_rows < 2 and fb.white_rows < 2)):
            # the panel's edge is B's: it shows in the colour band, and its black and white bands end
            # there too, so the edge shows in them against most backgrounds.  A blue line across a
            # dark wall at the frame's edge shows it in neither band (a false B on an empty scene),
            # nor did a blob 455 px from the marker; the curved edge of a light disc under a purple
            # wall, in the colour band in no row (a false B with the sensor's effects alone)
            self._reject(kind, r, b, "silhouette whose other colour would lie out of the frame, and whose border is "
                                     "not seen in its colour band and in its black or white band")
            return None
        if edge_on and not self._edge_on_spine_seen(fb):
            self._reject(kind, r, b, "edge-on strip whose spine edge is not seen")
            return None
        if edge_on and not self._band_heights_ok(img, fb, kind, b, b if kind == "S1" else r):
            self._reject(kind, r, b, "edge-on strip whose black and white bands are not the marker's heights")
            return None
        if edge_on and self._strip_columns_out_of_order(img, fb, kind, r if kind == "S2" else b):
            self._reject(kind, r, b, "edge-on strip not of its colour at full resolution, or with the other panel's "
                                     "colours on the wrong side of it there (a blend at their border)")
            return None
        if edge_on and not self._strip_ends_at_b(img, fb, kind):
            self._reject(kind, r, b, "edge-on strip that does not end at B: it changes there in one band only, not "
                                     "in the colour alone as beside the other panel")
            return None
        if kind != "pair" and self._border_inside_a_panel(img, fb, kind, edge_on):
            self._reject(kind, r, b, "silhouette whose black band, colour and white band all go on across B "
                                     "(a line inside a panel)")
            return None
        if lone:
            alone = "silhouette without its panel's other colour (" + ("green" if kind == "S2" else "yellow") + \
                    ") beside it"
            if not self._bands_end_at_border(img, self._outline_end(fb, kind, names, res), kind):
                self._reject(kind, r, b, alone + ", and its black band, colour and white band do not all end at "
                                                 "its border")
                return None
            if not self._band_heights_ok(img, fb, kind, b, b if kind == "S1" else r):
                self._reject(kind, r, b, alone + ", and its black and white bands are not the marker's heights")
                return None
        if self._why is not None:
            self._reject(kind, r, b, "accepted")
        fits: dict[str, VertexFit] = {n: f for n, f in zip(names, res) if f is not None}
        segs = [s for s in (r, b) if s is not None]
        bbox = (int(min(s.x for s in segs)), int(min(s.y for s in segs)), int(np.ceil(max(s.x + s.w for s in segs))),
                int(np.ceil(max(s.y + s.h for s in segs))))
        return Detection(self._features(fits), fits, kind, bbox, segments=(r, b), edge_on=edge_on)

    def _ends_one_column_out(self, img: np.ndarray, jobs: list, res: list) -> list:
        """A pair's L and R that the refinement did not find, refined once more with the red's
        (blue's) outer end a coarse column further out.  The coarse class of a panel's column
        at L (R) is often lost: that column mixes green and red into an orange of neither
        class, and noise in the red's dark channels splits the next one's run (seed 4 view 212:
        the red's box began 3 px right of L, and L's border window held one green pixel).
        Pairs only: beside a silhouette, a border found so is evidence for the silhouette (it
        let a clutter S1 through on an empty scene).  Seeds 0-5 under real light: L in 5 more
        views (0.002-0.76 px off), seeds 6-17: 2 L and 4 R more (0.06-0.95 px), ideal colours 2 L
        (0.5, 0.7 px); two columns out added an R where the truth has none."""
        ds = self.d.downsample
        again, where = [], []
        for k, job in enumerate(jobs[1:], 1):
            if res[k] is not None:
                continue
            if job.pair == ("green", "red") and job.right.x >= 2 * ds:
                seg = job.right
                again.append(JunctionJob(None, replace(seg, x=seg.x - ds, w=seg.w + ds), job.pair, need_bottom=False))
            elif job.pair == ("blue", "yellow") and job.left.x + job.left.w <= img.shape[1] - 2 * ds:
                again.append(JunctionJob(replace(job.left, w=job.left.w + ds), None, job.pair, need_bottom=False))
            else:
                continue
            where.append(k)
        if not again:
            return res
        out = list(res)
        for k, f in zip(where, self._refiner.refine(img, again)):
            out[k] = f
        return out

    def _blurred_pair(self, img: np.ndarray, r: Segment, b: Segment, names: list, res: list) -> list:
        """The pair's B (and L and R where found) from the model of its blurred colour band
        (:mod:`vdock.vision.blurred_border`) where that finds a motion blur of ``BLUR_MIN_PX``
        or more and explains the band (its rms within ``FIT_RMS_MAX`` of B's step): the ramps
        of L, B and R may then overlap, and the area method reads a mix of them.  Under real
        light (seeds 0-5, the 165 pairs whose band looked blurred) the model took the views
        with B over 0.6 px off from 259 to 222 of 1414; it put B 0.5 px farther off than the
        area method in 3 of the 95 views it explained within 3 %, but in 5 of the 6 it
        explained only within 5-8 %."""
        fb = res[0]
        mid = _mids(names, res)
        ub = mid["B"]
        ul, ur = mid.get("L", r.left), mid.get("R", b.right)
        if not ul < ub < ur:
            return res
        out = blurred_pair(img, self._refiner.tone, fb.v, fb.v_bottom, ul, ub, ur)
        if out is None:
            return res
        u_l, u_b, u_r, blur, rms, step = out
        if not (blur >= BLUR_MIN_PX and rms <= FIT_RMS_MAX * step and abs(u_b - ub) <= max(3.0, 0.5 * blur)):
            return res  # (written so that a NaN fails it)
        self._note(f"pair at x={ub:.1f}: a motion blur of {blur:.1f} px, B from the blurred band's model at "
                   f"x={u_b:.1f}")
        return _moved(names, res, mid, {"B": u_b, "L": u_l, "R": u_r})

    def _modelled_silhouette(self, img: np.ndarray, kind: str, seg: Segment, names: list,
                             res: list) -> tuple[list, Optional[tuple[np.ndarray, float]]]:
        """A silhouette's B (and its panel's other border, where found) from the model of its
        colour, black and white bands (:mod:`vdock.vision.blurred_border`): the background beside
        B is one colour per band, blurred or not.  The area method must take a background it
        knows nothing of at the window's end, and a motion blur mixes it into the window; the
        model explains both.  Taken where the model explains the bands (its rms within
        ``FIT_RMS_MAX`` of B's largest step), puts B within max(3 px, half the blur) of the area
        method's, and finds a blur up to ``SILHOUETTE_BLUR_MAX_PX``.  Under real light (seeds
        0-5, 991 silhouettes) it took the views with B over 0.6 px off from 221 to 140 of 1413,
        and the u_B median from 0.17 to 0.11 px.  Where the black and white bands run on past
        the colour's border, the other panel lies beside B nearly edge-on (an S3 view whose red
        or blue strip the coarse search did not segment), and B is fitted with that panel: the
        views over 0.6 px off went from 140 to 127, the u_B p95 from 1.38 to 1.10 px.

        Where the model finds the other panel's strip beside B (:meth:`_strip_of_partner`), B
        may lie that strip's width and the blur from the area method's border, and the strip's
        far border becomes the other vertex, appended to ``names`` (:meth:`_hidden_vertex`).
        Returns the fits and, where the model is taken, the colours it gives the black band,
        the silhouette's colour and the white band (3 x 3, BGR levels) with its blur
        (:meth:`_model_bands_ok`)."""
        fb = res[0]
        partner = "R" if kind == "S1" else "L"
        mid = _mids(names, res)
        ub = mid["B"]
        far = mid.get(partner, seg.right if kind == "S1" else seg.left)
        if (far - ub) * (1 if kind == "S1" else -1) <= 0:
            return res, None
        out = blurred_silhouette(img, self._refiner.tone, fb.v, fb.v_bottom, ub, far)
        if out is None:
            return res, None
        u_b, u_far, blur, rms, step, hidden, colours = out
        levels = self._levels_of(colours[:3])
        strip = self._strip_of_partner(kind, hidden, levels, colours[3])
        # with the other panel's strip beside B (of that panel's colour), the area method's border
        # may lie anywhere over the strip and its ramps, towards the background: there B may be
        # as far from it as the strip's width and the blur, or the border window's half-width
        # where that is the wider (real light, seeds 0-5: 8 S3 views found as an S2 had the area
        # method's B 6-10 px out at the strip's far edge, the model's within 1.2 px of the truth;
        # seed 5 view 92, under a 1.5-px blur, 6.4 px out, past R into the yellow)
        out_side = (ub - u_b) * (1.0 if kind == "S2" else -1.0)
        over_strip = strip and 0.0 <= out_side <= hidden + max(blur, float(self.d.edge_halfwidth_px))
        if not (blur <= SILHOUETTE_BLUR_MAX_PX and rms <= FIT_RMS_MAX * step
                and (abs(u_b - ub) <= max(3.0, 0.5 * blur) or over_strip)):
            return res, None  # (written so that a NaN fails it)
        beside = "" if math.isnan(hidden) else (f", with the other panel beside it nearly edge-on (its bands run on "
                                                 f"past B; its {'red' if kind == 'S1' else 'blue'} {hidden:.1f} px)")
        self._note(f"{kind} at x={ub:.1f}: B from the model of its bands at x={u_b:.1f} (a blur of {blur:.1f} px)"
                   + beside)
        # the other border (R or L: two colours of one panel, no unknown background) is the area
        # method's without a motion blur (under ideal colours the model's was the worse: the
        # L/R median 0.021 -> 0.034 px), and where the model's is not as near it as B must be
        # (real light, seed 4 view 38: the model's R 22 px from the truth, nearer L, a swap)
        near = abs(u_far - mid.get(partner, math.nan)) <= max(3.0, 0.5 * blur)
        res = _moved(names, res, mid, {"B": u_b, partner: u_far if blur >= BLUR_MIN_PX and near else math.nan})
        if strip:
            self._hidden_vertex(kind, names, res, hidden)
        return res, (None if levels is None else (levels, blur))

    @staticmethod
    def _outline_end(fb: VertexFit, kind: str, names: list, res: list) -> VertexFit:
        """Where a silhouette's marker ends on the background's side: at B, or, where the model
        found the other panel's strip beside B (its far border R beside an S2, L beside an S1:
        :meth:`_hidden_vertex`), past that panel's other colour, as foreshortened as the strip
        (``PANEL_OVER_SEGMENT``).  There the black band, colour and white band end; judged at B,
        they ran on over the strip, and such S3 views were rejected (real light, seeds 6-17: 4
        found so, B 0.15-1.1 px off; none on seeds 0-5, where a 14-px blur leaves the panel's
        end too soft to judge)."""
        other = "R" if kind == "S2" else "L"
        if other not in names or res[names.index(other)] is None:
            return fb
        fo = res[names.index(other)]
        end = fo.u + (PANEL_OVER_SEGMENT - 1.0) * (fo.u - fb.u)
        return replace(fb, u=end, u_bottom=fb.u_bottom + end - fb.u)

    def _strip_of_partner(self, kind: str, hidden: float, levels: Optional[np.ndarray], light: np.ndarray) -> bool:
        """Is the strip the model found beside B (``hidden`` px wide, colour ``light``) the other
        panel's blue (beside an S2) or red (an S1)?  Its colour has the banding between the
        model's black and white (``levels``) and is that panel's."""
        if math.isnan(hidden) or levels is None:
            return False
        strip = self._levels_of(light[None])
        return strip is not None and self._class_between(levels[0], strip[0], levels[2]) == (4 if kind == "S2" else 1)

    def _hidden_vertex(self, kind: str, names: list, res: list, hidden: float) -> None:
        """The other panel's far border (R beside an S2, L beside an S1) where the model found
        that panel's strip beside B (:meth:`_strip_of_partner`): B + (-) the strip's width,
        appended to ``names`` and ``res``, where that is ``HIDDEN_VERTEX_MIN_PX`` or more.
        Such S3 views were found as silhouettes with R (L) missing: under real light (seeds 0-5)
        12 of the 36 views that found B and missed R; there the strip's width was within 0.4 px
        of R - B.  The vertex's rows are B's (the strip is a few px wide)."""
        other = "R" if kind == "S2" else "L"
        if hidden < HIDDEN_VERTEX_MIN_PX or (other in names and res[names.index(other)] is not None):
            return
        fb = res[0]
        du = hidden if kind == "S2" else -hidden
        f = VertexFit(fb.u + du, fb.v, fb.v_bottom, fb.u_bottom + du, fb.rms)
        if other in names:
            res[names.index(other)] = f
        else:
            names.append(other)
            res.append(f)
        self._note(f"{kind} at x={fb.u:.1f}: {other} at x={f.u:.1f}, the far border of the other panel's "
                   f"{'blue' if kind == 'S2' else 'red'} strip that the model found beside B")

    def _class_between(self, k: np.ndarray, c: np.ndarray, w: np.ndarray) -> int:
        """The colour model's class of ``c`` between the black ``k`` and white ``w`` (BGR levels),
        without the black's grey test, as in the full-resolution columns (kernels.band_class)."""
        return int(band_class(k, c, w, self._lut, *self._model[2:], 9.0))

    def _levels_of(self, light: np.ndarray) -> Optional[np.ndarray]:
        """Colours in linear light as levels (the camera's response), or None where one lies
        off the scale of light (2 % slack) or is NaN: a piece squeezed under a wide blur takes
        any colour (real light, seed 0 view 138: under a 17-px blur black 0, the blue's green
        and red channels 255, and B 8 px off)."""
        tone = self._refiner.tone
        out = levels_of(light, tone, 0.02 * (tone[-1] - tone[0]))
        return None if math.isnan(out[0, 0]) else out

    def _model_bands_ok(self, kind: str, f: VertexFit, bands: Optional[tuple[np.ndarray, float]]) -> bool:
        """B's banding judged on the colours of a silhouette's model (:meth:`_modelled_silhouette`)
        where the full-resolution columns fail it: under a motion blur as wide as the segment,
        every column next to B mixes in the background, and the model's pieces are what lies
        under the blur.  The colour model's relations, as in the columns (without the black's
        grey test).  Under real light (seeds 0-5) it found B in 5 more views, 0.06-0.26 px from
        the truth, with no false B on the 299 empty scenes."""
        if bands is None:
            return False
        (k, c, w), blur = bands
        ok = self._class_between(k, c, w) > 0
        if ok:
            self._note(f"{kind} at x={f.u:.1f}: its bands pass on its model's colours (black, colour, white under a "
                       f"blur of {blur:.1f} px), not in the columns next to B")
        return ok

    def track(self, img: np.ndarray, prev: Detection, shift_px: float = 0.0) -> Optional[Detection]:
        """Refine from ``prev``'s seeds moved ``shift_px`` sideways (the predicted image motion),
        with no coarse search: the same vertices as ``prev``, or None when they do not hold
        (the caller searches then).  It holds when B refines with its banding, within
        max(3 px, dl / 4) of where it is predicted, with dl within 25 % of the last."""
        img = _bgr(img)
        if not math.isfinite(shift_px):
            return None
        seeds = prev.seeds
        if seeds is None:
            return None
        r, b = (None if s is None else shifted(s, shift_px) for s in seeds)
        det = self._refine_candidate(img, prev.kind, r, b, "L" in prev.raw, "R" in prev.raw, prev.edge_on)
        if det is None or sorted(det.raw) != sorted(prev.raw):
            return None
        pb, fb = prev.raw["B"], det.raw["B"]
        dl0, dl1 = pb.v_bottom - pb.v, fb.v_bottom - fb.v
        if abs(fb.u - (pb.u + shift_px)) > max(3.0, 0.25 * dl0) or abs(dl1 - dl0) > 0.25 * dl0:
            return None
        det.tracked = True
        return det

    def _back_beyond(self, small: np.ndarray, seg: Segment, side: str, origin: tuple[int, int],
                     spread_max: float = 1.2) -> bool:
        """Is the coarse image, 4 to 7 columns out from ``seg`` at mid-band, a grey under the
        segment's own light (the panels' grey back): its channels in the same proportions as the
        segment's white reference, within ``spread_max``?  True when that is out of the frame."""
        refs = self._refs(seg)
        if refs is None:
            return False
        x0, x1, yt, yb, _, _ = self._mid_band(seg, origin)
        x0, x1, yt, yb = int(x0), int(x1), max(0, yt), max(0, yb)
        xs = slice(max(0, x0 - 7), max(0, x0 - 3)) if side == "left" else slice(x1 + 3, x1 + 7)
        patch = small[yt:yb, xs].reshape(-1, 3)
        if not len(patch):
            return True
        px = np.median(patch, axis=0)
        if px.max() < 20.0 or px.sum() > 1.1 * sum(refs[1]):
            return False
        ratio = px / np.maximum(np.array(refs[1], float), 1.0)
        return bool(ratio.max() <= spread_max * ratio.min())

    def _silhouette_plausible(self, img: np.ndarray, kind: str, seg: Segment, other_colour: bool) -> bool:
        """A silhouette's panel shows its other colour beside it (yellow right of an S1 blue,
        green left of an S2 red), unless that side is out of the frame or the panel is seen so
        near edge-on (a strip) that the other colour is a sub-pixel sliver.  A lone
        red or blue blob under something dark, above something light, is clutter."""
        ds = self.d.downsample
        if other_colour or self._strip(seg):
            return True
        W = img.shape[1]
        return seg.x + seg.w >= W - ds if kind == "S1" else seg.x <= ds

    def _strip(self, seg: Segment) -> bool:
        """Is ``seg`` a strip (a panel seen near edge-on), two coarse columns wide at most?  A strip
        of 2-3 px falls on one coarse column or two, as it lands within a pixel (a 2-px strip
        moved by 3/8 to 13/8 px took two, and was judged as a lone silhouette: not found)."""
        return seg.w <= self._strip_max_px

    @staticmethod
    def _edge_on_spine_seen(fb: VertexFit) -> bool:
        """A silhouette let through as a panel seen edge-on (a strip, no other colour
        beside it) shows the spine's edge in its colour band (2 rows or more), or, against a wall
        of its own colour, in both the black and the white band (2 rows or more each).  A patch
        of background under the corner of a dark blob, above a light one, shows neither: such
        patches passed for B in 2 of 900 empty scenes, and in a docking run one led the robot
        away from the dock."""
        return fb.colour_rows >= 2 or (fb.black_rows >= 2 and fb.white_rows >= 2)

    def _band_heights_ok(self, img: np.ndarray, f: VertexFit, kind: str, blue: Optional[Segment],
                         seg: Optional[Segment]) -> bool:
        """An edge-on strip's black band ends where the marker's does, ``top_band_cm / border_cm``
        times the border line above B, and its white band ``bottom_band_cm / border_cm`` times it
        below the line's end, within 30 % (or where the frame ends).  A strip has too little
        else to tell it from a dark blob over a light one with a sliver of colour between; the
        bands' heights do not change with light or blur."""
        H = img.shape[0]
        c = self._band_column(f, kind, blue, seg)
        if not 0 <= c < img.shape[1]:
            return False
        b = self.cfg.benchmark
        dl = f.v_bottom - f.v
        col = img[:, c].astype(np.float64)
        t1, b0 = math.floor(f.v) - 1, math.ceil(f.v_bottom) + 1
        exp_k, exp_w = dl * b.top_band_cm / b.border_cm, dl * b.bottom_band_cm / b.border_cm
        ka, wb = max(0, int(t1 - 0.5 * exp_k)), min(H, int(b0 + 0.5 * exp_w) + 1)
        if t1 - ka < 1 or wb - b0 < 1:
            return False
        k, w = np.median(col[ka:t1], axis=0), np.median(col[b0:wb], axis=0)
        scale = np.maximum(w - k, 8.0)

        like = lambda ref: np.max(np.abs(col - ref) / scale, axis=1) <= 0.4  # noqa: E731

        def extent(start: int, step: int, ok: np.ndarray) -> tuple[int, bool]:
            """Rows like the band from ``start`` on (up to two odd rows in a row are noise), and
            whether the frame ended first."""
            r, miss, n = start, 0, 0
            while 0 <= r < H:
                if ok[r]:
                    n, miss = n + 1 + miss, 0
                elif miss == 2:
                    return n, False
                else:
                    miss += 1
                r += step
            return n, True

        hk, k_clipped = extent(t1, -1, like(k))
        hw, w_clipped = extent(b0, 1, like(w))
        return ((k_clipped or 0.7 * exp_k <= hk + 1 <= 1.3 * exp_k)
                and (w_clipped or 0.7 * exp_w <= hw + 1 <= 1.3 * exp_w))

    def _bands_end_at_border(self, img: np.ndarray, f: VertexFit, kind: str) -> bool:
        """Do the black band above B, the colour and the white band below it all end at the
        silhouette's border?  Outside the marker is background, which cannot look like all
        three.  A blob of the colour on a floor or a wall, whose "bands" are that floor or wall
        above and below it, shows them going on past its edge; a floor of the colour between a
        dark blob and a light one goes on past the blobs' edge.  A band "goes on" where each
        channel changes by under a quarter of that channel's span from black to white (at least
        12 levels): under a warm light the blue's span is a third smaller than the red's, and a
        pink wall beside a red panel differs from it in blue and green only."""
        steps = self._band_steps(img, f, kind)
        return steps is not None and (steps == () or min(steps) > 0.25)

    def _border_inside_a_panel(self, img: np.ndarray, f: VertexFit, kind: str, strip: bool) -> bool:
        """Do the black band, the colour and the white band all go on across a silhouette's B
        unchanged (each channel within a tenth of its span)?  Then the marker goes on past it:
        B is no edge of the marker but a line inside a panel (a blue panel in pieces under a
        shadow's edge: the piece right of the line taken as an S1 with the panel's yellow beside
        it, B 42 px off, near the dock).  A true silhouette's marker ends at B (background there),
        or the other panel's strip or a wall of the panel's colour lies beyond it, and then its
        colour or its bands change.  Inside is B's first pixel in a ``strip`` (a panel seen
        edge-on, 2-3 px: past it lies background again), else 2-4 px in."""
        steps = self._band_steps(img, f, kind, ins=[self._first_inside(f, kind)] if strip else None)
        return steps is not None and steps != () and max(steps) < 0.1

    @staticmethod
    def _first_inside(f: VertexFit, kind: str) -> int:
        """B's first pixel inside its segment: where a strip 2-3 px wide is judged."""
        return int(math.floor(f.u + 1.0)) if kind == "S1" else int(math.floor(f.u))

    def _strip_ends_at_b(self, img: np.ndarray, f: VertexFit, kind: str) -> bool:
        """Does a panel seen edge-on end at B?  Beyond B lies background or the other panel.
        Background is one surface down the three bands, so it looks like one of them at most:
        at least two of the black band, the colour and the white band change across B (by a
        quarter of a channel's span, as in :meth:`_bands_end_at_border`; against a wall of the
        strip's own colour only the black and white do).  The other panel, facing the camera
        beside it, goes on in the black and white bands and changes the colour only.  Where the
        frame or a band ends it is not judged.  Real light, seeds 0-29: of the 78 edge-on
        detections it rejected 4, each with B 1.5-15.3 px off; seeds 30-41, 1 (3.2 px off)."""
        steps = self._band_steps(img, f, kind, ins=[self._first_inside(f, kind)])
        if not steps:
            return True
        k, c, w = (x > 0.25 for x in steps)
        return k + c + w >= 2 or (c and not k and not w)

    def _band_steps(self, img: np.ndarray, f: VertexFit, kind: str, ins: Optional[list] = None) -> Optional[tuple]:
        """How much the black band, the colour and the white band change across a silhouette's
        B: per band the largest channel change from 2-4 px inside (or columns ``ins``) to 3-5 px out, over that
        channel's span from black to white (at least 48 levels; :func:`kernels.band_steps`, up
        to 16 rows a band); () where the frame ends outside, None where it ends inside or a band
        has under 2 rows."""
        H, W = img.shape[:2]
        dl = f.v_bottom - f.v
        b = self.cfg.benchmark
        out = -1 if kind == "S1" else 1  # the side of B away from the segment
        ins = [int(round(f.u - out * j)) for j in (2, 3, 4)] if ins is None else ins
        outs = [int(round(f.u + out * j)) for j in (3, 4, 5)]
        if not all(0 <= c < W for c in ins):
            return None
        if not all(0 <= c < W for c in outs):
            return ()  # the frame ends there
        kh, wh = dl * b.top_band_cm / b.border_cm, dl * b.bottom_band_cm / b.border_cm
        rows = ((max(0, int(f.v - 0.6 * kh)), int(math.floor(f.v)) - 1),
                (int(math.ceil(f.v)) + 1, int(math.floor(f.v_bottom))),
                (int(math.ceil(f.v_bottom)) + 2, min(H, int(f.v_bottom + 0.6 * wh) + 1)))
        if any(r1 - r0 < 2 for r0, r1 in rows):
            return None
        steps = band_steps(img, np.array(rows, np.int64), np.array(ins, np.int64), np.array(outs, np.int64))
        return tuple(steps.tolist())

    # ------------------------------------------------------------------ fine
    def _band_column(self, f: VertexFit, kind: str, blue: Optional[Segment], seg: Optional[Segment]) -> int:
        """The column inside the segment where B's bands are checked (right of B in S3 and S1,
        left in S2); a border on a pixel boundary rounds towards the segment, so that a 2-px
        strip (a panel seen edge-on) holds it.  A silhouette's column stays within its segment
        and is no nearer B than B's first whole pixel: 2 px in from a border early in its pixel
        was beside a 1.5-px strip, not on it (real light, seed 2 view 118: not found)."""
        dl = f.v_bottom - f.v
        if kind == "pair":
            # inside the blue segment: a blurred spine is a purple of neither colour next to B
            c = int(round(f.u)) + 1
            if blue is not None:
                c = max(c, int(math.floor(blue.x + min(2.0, 0.5 * blue.w))))
        elif kind == "S1":
            # as deep inside as half the border line or half the segment: a motion blur mixes
            # the background into the columns next to a silhouette's border
            c = math.ceil(f.u - 0.5) + 2
            if seg is not None:
                c = max(c, int(math.floor(f.u + min(0.5 * dl, 0.5 * (seg.x + seg.w - f.u)))))
                # but within the segment, and at least the first whole column inside B (a strip)
                c = max(min(c, int(math.ceil(seg.x + seg.w)) - 1), math.ceil(f.u + 0.5))
        else:
            c = math.floor(f.u + 0.5) - 2
            if seg is not None:
                c = min(c, int(math.ceil(f.u - min(0.5 * dl, 0.5 * (f.u - seg.x)))))
                c = min(max(c, int(math.floor(seg.x))), math.floor(f.u - 0.5))
        return c

    def _bands_ok(self, img: np.ndarray, f: VertexFit, kind: str, blue: Optional[Segment] = None,
                  seg: Optional[Segment] = None, red: Optional[Segment] = None) -> bool:
        """Full-resolution check of B's banding: a black band at least ~half as tall as the
        border line above it and a white one below, with the colour model's relations
        (vision/kernels.band_class) to the colour band between them.

        In the column next to B (:meth:`_band_column`) or, where a glossy print's highlight lies
        over it, in the middle of B's segment (of either segment of a pair), with the band rows
        moved along the segment's slope: a highlight makes the black band a grey there."""
        if self._bands_ok_at(img, f, self._band_column(f, kind, blue, seg), 0.0, 0):
            return True
        for s in (blue, red) if kind == "pair" else (seg,):
            if s is None or s.w < 4 * self.d.downsample:
                continue
            c = int(round(s.x + 0.5 * s.w - 0.5))
            # the band's rows there, relative to B's: the coarse top and bottom lines' slopes
            at = (c - f.u) / max(s.w, 1.0)
            dt, db = at * (s.top_r - s.top_l), at * (s.bot_r - s.bot_l)
            if self._bands_ok_at(img, f, c, dt, db, margin=2):
                return True
        return False

    def _bands_ok_at(self, img: np.ndarray, f: VertexFit, c: int, dt: float, db: float, margin: int = 0) -> bool:
        """:meth:`_bands_ok` in column ``c``, whose band top lies ``dt`` and bottom ``db`` rows
        below B's, its rows ``margin`` rows further from the band edges."""
        return self._band_class_at(img, f, c, dt, db, margin) > 0

    def _band_class_at(self, img: np.ndarray, f: VertexFit, c: int, dt: float, db: float, margin: int = 0) -> int:
        """The colour class (1-4) of column ``c`` with B's banding (as :meth:`_bands_ok_at`), or 0
        where it has none or the bands leave the frame."""
        H, W = img.shape[:2]
        v, v_bottom = f.v + dt, f.v_bottom + db
        dl = f.v_bottom - f.v
        m = max(1, int(round(0.55 * dl)))
        t1 = math.floor(v) - 1 - margin
        b0 = math.ceil(v_bottom) + 2 + margin
        t0, b1 = t1 - m, b0 + m
        # near the dock the black band leaves the top of the frame: check what is left of it
        t0, b1 = max(0, t0), min(H, b1)
        if not (0 <= c < W) or t1 - t0 < min(3, m) or b1 - b0 < min(3, m):
            return 0
        v0, v1 = math.ceil(v) + 1 + margin, math.floor(v_bottom) - margin
        if v1 <= v0:
            v0, v1 = int(round(0.5 * (v + v_bottom))), int(round(0.5 * (v + v_bottom))) + 1
        # (no grey test of the black: see the kernel)
        return int(column_band_class(img, c, t0, t1, v0, v1, b0, b1, self._lut, *self._model[2:]))

    # ------------------------------------------------------------------ output
    def _features(self, fits: dict[str, VertexFit]) -> Features:
        names = list(fits)
        pts = [(fits[n].u, fits[n].v) for n in names] + [(fits["B"].u_bottom, fits["B"].v_bottom)]
        if self._undistort:
            arr = cv2.undistortPoints(np.array(pts, np.float64).reshape(-1, 1, 2), self._K, self._dist, P=self._K)
            pts = arr.reshape(-1, 2).tolist()
        verts = {k: None for k in ("L", "B", "R")}
        for i, n in enumerate(names):
            verts[n] = Vertex(float(pts[i][0]), float(pts[i][1]))
        b_top, b_bot = pts[names.index("B")], pts[-1]
        dl = math.hypot(b_bot[0] - b_top[0], b_bot[1] - b_top[1])
        return Features(True, verts["L"].u if verts["L"] else None, verts["B"].u,
                        verts["R"].u if verts["R"] else None, dl, verts)

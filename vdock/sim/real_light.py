"""Real light for the renderer: a printed marker seen by a real camera, seeded, one severity knob.

The ideal renderer paints the marker in benchmark.md's design colours.  A print on
paper under room light never looks like that; this module models what changes,
in the order light goes through it:

- :class:`PrintLook` (one per print): each ink's hue shifted, its saturation and
  value lowered; a black ink that is a dark, tinted grey; a paper that is not
  white but a slightly warm light grey.  Inks are multiplied onto the paper, so no
  ink is ever lighter than the paper in any channel (as on a real print).
- :class:`Light` (one per site or run): an illuminant of 2700-6500 K that the
  camera white-balances only partly, an exposure, the lens's vignetting.
- per frame (:meth:`Light.apply`): a soft-edged shadow across part of the view in
  about a third of the frames, a specular highlight of the glossy print on the
  marker, horizontal motion blur (the caller passes the blur of the camera's turn
  during the exposure), defocus, shot noise plus read noise, JPEG: one compiled
  pass (:mod:`vdock.sim.light_kernels`) and, with the print in view, JPEG only in
  the blocks around it (:func:`jpeg_box`, identical there to a whole-frame JPEG).

Severity 0 is the ideal camera (the image is returned unchanged); severity 1 is at
least as harsh as each effect's range above.  All randomness comes from the
generator the caller passes, so a seed gives the same frames.
"""

from __future__ import annotations

import colorsys
import copy
import math
from dataclasses import dataclass, field
from typing import Optional

import cv2
import numpy as np

from vdock.srgb import decode as srgb_decode
from vdock.sim.light_kernels import curves, expose, noise_bank
from vdock.sim.nuisance import box_kernel

_INKS = ("red", "green", "blue", "yellow")
# the groups of effects, for ablation (the accuracy table per effect): all on by default
EFFECTS = frozenset({"ink", "illuminant", "shade", "sensor"})

def blackbody_rgb(kelvin: float) -> np.ndarray:
    """Linear RGB of a blackbody at ``kelvin`` relative to 6500 K (= (1, 1, 1)).

    Tanner Helland's fit of the Planckian locus in sRGB, decoded to linear."""

    def srgb(t: float) -> np.ndarray:
        t = t / 100.0
        r = 255.0 if t <= 66 else 329.698727446 * (t - 60) ** -0.1332047592
        g = 99.4708025861 * math.log(t) - 161.1195681661 if t <= 66 else 288.1221695283 * (t - 60) ** -0.0755148492
        b = 255.0 if t >= 66 else (0.0 if t <= 19 else 138.5177312231 * math.log(t - 10) - 305.0447927307)
        return srgb_decode(np.clip(np.array([r, g, b]) / 255.0, 0.0, 1.0))

    return srgb(kelvin) / srgb(6500.0)


def _rgb255(h: float, s: float, v: float) -> list[float]:
    return [255.0 * c for c in colorsys.hsv_to_rgb(h % 1.0, min(max(s, 0.0), 1.0), min(max(v, 0.0), 1.0))]


@dataclass
class PrintLook:
    """The sRGB colours (0-255, RGB order as in the config) one print shows under white light."""

    colours: dict  # name -> [r, g, b] for red, green, blue, yellow, black, white
    gloss: float = 0.0  # 0..1: strength of the glossy print's specular highlights

    @staticmethod
    def of(design, rng: np.random.Generator, severity: float, effects: frozenset = EFFECTS) -> "PrintLook":
        """A random print of the design colours (``benchmark.colours``) at ``severity`` 0..1
        (the design colours themselves without ``"ink"`` in ``effects``; a glossy one with "shade")."""
        s = float(severity)
        if s <= 0 or "ink" not in effects:
            if s > 0 and "shade" in effects:
                return PrintLook({k: list(getattr(design, k)) for k in (*_INKS, "black", "white")},
                                 float(s * rng.uniform(0.0, 0.5)))
            return PrintLook({k: list(getattr(design, k)) for k in (*_INKS, "black", "white")}, 0.0)
        # paper: value 0.94 down to 0.74, slightly warm (hue 30-50 deg, saturation up to 0.08)
        paper = np.array(_rgb255(rng.uniform(30, 50) / 360.0, s * rng.uniform(0.0, 0.08),
                                 0.94 - s * rng.uniform(0.0, 0.20)))
        white = np.array(design.white, float)
        out = {"white": paper.tolist()}
        for name in _INKS:
            h, sat, val = colorsys.rgb_to_hsv(*(np.array(getattr(design, name), float) / 255.0))
            h += s * rng.uniform(-10.0, 10.0) / 360.0
            sat *= 1.0 - s * rng.uniform(0.0, 0.45)
            val *= 1.0 - s * rng.uniform(0.0, 0.35)
            ink = np.array(_rgb255(h, sat, val)) / np.maximum(white, 1.0)  # ink transmittance
            out[name] = np.clip(ink * paper, 0, 255).tolist()
        # black ink: value up to 0.3, tinted
        out["black"] = _rgb255(rng.uniform(0, 1), s * rng.uniform(0.0, 0.3),
                               float(np.asarray(design.black).max()) / 255.0 + s * rng.uniform(0.0, 0.22))
        return PrintLook(out, float(s * rng.uniform(0.0, 0.5)) if "shade" in effects else 0.0)


@dataclass
class Light:
    """One site's light and camera: illuminant, partial white balance, exposure, vignetting,
    plus the ranges its frames draw shadows, highlights, noise and compression from."""

    severity: float = 0.0
    kelvin: float = 6500.0
    wb_fraction: float = 1.0  # how much of the illuminant's cast the camera's white balance removes
    exposure: float = 1.0
    vignetting: float = 0.0  # light lost in the image corners (0.45 = 45 %)
    gloss: float = 0.0
    shot_full_well: float = 1e9  # photo-electrons at full scale: shot noise sd = sqrt(x / N)
    read_sigma: float = 0.0  # read noise sd, 8-bit levels at linear full scale
    effects: frozenset = EFFECTS
    rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0), repr=False)

    @staticmethod
    def of(rng: np.random.Generator, severity: float, gloss: float = 0.0, effects: frozenset = EFFECTS) -> "Light":
        """A random site's light at ``severity`` 0..1, with only the groups in ``effects``."""
        s = float(severity)
        if s <= 0:
            return Light(rng=rng)
        lt = Light(
            severity=s,
            kelvin=6500.0 - s * rng.uniform(0.0, 3800.0),
            wb_fraction=1.0 - s * rng.uniform(0.1, 0.5),
            exposure=float(np.exp(s * rng.uniform(np.log(0.5), np.log(1.4)))),
            vignetting=s * rng.uniform(0.0, 0.45),
            gloss=gloss,
            shot_full_well=float(np.exp(min(rng.uniform(np.log(300.0), np.log(3000.0)) / s, np.log(1e9)))),
            read_sigma=s * rng.uniform(0.5, 3.0),
            effects=frozenset(effects),
            rng=rng,
        )
        if "illuminant" not in effects:
            lt.kelvin, lt.wb_fraction, lt.exposure = 6500.0, 1.0, 1.0
        if "shade" not in effects:
            lt.vignetting, lt.gloss = 0.0, 0.0
        if "sensor" not in effects:
            lt.shot_full_well, lt.read_sigma = 1e9, 0.0
        return lt

    def channel_gains(self) -> np.ndarray:
        """BGR gain of the light after the camera's white balance, times the exposure (kept
        for the light's values: a frame asks for it each time)."""
        key = (self.kelvin, self.wb_fraction, self.exposure)
        if getattr(self, "_gains", (None,))[0] != key:
            rgb = blackbody_rgb(self.kelvin) ** (1.0 - self.wb_fraction)
            rgb = rgb / rgb[1]  # balance keeps green
            self._gains = (key, (self.exposure * rgb[::-1]).astype(np.float32))
        return self._gains[1]

    def _shadow(self, h: int, w: int) -> np.ndarray:
        """A soft-edged half-plane of shade (down to 35 % of the light) at a random angle:
        depth, cos, sin of its normal, edge width, a point on its edge (what :func:`expose` takes)."""
        rng, s = self.rng, self.severity
        depth = 1.0 - s * rng.uniform(0.2, 0.65)
        ang = rng.uniform(0, 2 * math.pi)
        width = rng.uniform(4.0, 60.0)
        cx, cy = rng.uniform(0.15, 0.85) * w, rng.uniform(0.15, 0.85) * h
        return np.array([depth, math.cos(ang), math.sin(ang), width, cx, cy])

    def apply(self, img: np.ndarray, marker_alpha: Optional[np.ndarray] = None, blur_px: Optional[float] = None,
              jpeg: bool = True, alpha_at: tuple[int, int] = (0, 0)) -> np.ndarray:
        """The camera's uint8 BGR frame of the scene ``img`` (uint8 BGR, as under white light).

        ``marker_alpha`` (float32 or None): where the print is, for its highlights; the whole
        frame, or a box of it whose top-left pixel is ``alpha_at`` (x, y).
        ``blur_px``: horizontal motion blur during the exposure; None draws one at random."""
        if self.severity <= 0:
            return img
        rng, s = self.rng, self.severity
        h, w = img.shape[:2]
        shade, sensor = "shade" in self.effects, "sensor" in self.effects
        shadow = _NO_SHADOW
        if shade and rng.random() < 1.0 / 3.0:
            shadow = self._shadow(h, w)
        blob = _NO_BLOB
        if marker_alpha is not None and self.gloss > 0 and rng.random() < 0.4:
            at = _pixel_on_print(marker_alpha, rng)
            if at is not None:
                sig = rng.uniform(3.0, 25.0)
                amp = self.gloss * rng.uniform(0.3, 1.0) * self.exposure
                blob = np.array([amp, at[0] + alpha_at[0], at[1] + alpha_at[1], sig])
        if blur_px is None:
            blur_px = s * rng.uniform(0.0, 15.0) if sensor and rng.random() < 0.5 else 0.0
        box = box_kernel(blur_px)[0] if blur_px >= 0.5 else _NO_TAPS
        taps = defocus_taps(0.2 + s * rng.uniform(0.0, 0.7)) if sensor and rng.random() < 0.5 else _NO_TAPS
        seed = int(rng.integers(1 << 31))
        alpha = _NO_ALPHA if marker_alpha is None else np.ascontiguousarray(marker_alpha, np.float32)
        out = expose(img.reshape(h, -1), curves(), self.channel_gains(), float(self.vignetting), shadow,
                     blob, alpha, int(alpha_at[0]), int(alpha_at[1]), box, taps, noise_bank(), seed,
                     1.0 / self.shot_full_well, (self.read_sigma / 255.0) ** 2).reshape(h, w, 3)
        if jpeg and sensor and rng.random() < 0.7:
            quality = int(rng.uniform(60, 95))
            cols = np.flatnonzero(marker_alpha.any(axis=0)) if marker_alpha is not None else ()
            if len(cols):  # the blocks the print's colours reach, blurred
                rows = np.flatnonzero(marker_alpha.any(axis=1))
                reach = len(box) // 2 + len(taps) // 2 + 1
                x0, y0 = int(cols[0]) + alpha_at[0] - reach, int(rows[0]) + alpha_at[1] - reach
                x1, y1 = int(cols[-1]) + alpha_at[0] + 1 + reach, int(rows[-1]) + alpha_at[1] + 1 + reach
                jpeg_box(out, quality, (x0, y0, x1, y1))
            else:  # no print in view: the whole frame, as a false detection may come from anywhere
                jpeg_box(out, quality, (0, 0, w, h))
        return out


DEFOCUS_CUT = 1e-3  # the share of a Gaussian's weight its taps may leave out


def defocus_taps(sigma: float, cut: float = DEFOCUS_CUT) -> np.ndarray:
    """OpenCV's Gaussian taps for ``sigma`` (float32, summing to 1), as few as leave out less than
    ``cut`` of the sampled Gaussian's weight: at a full black-to-white edge that changes a pixel by
    0.26 of a level at most, below the read noise (0.5 levels and more).  Sigmas below 0.257 px
    give one tap (no defocus: 99.9 % of the weight is in the centre pixel), up to 0.523 px 3 taps,
    up to 0.808 px 5, then 7 (7 or fewer are summed in registers)."""
    r = math.ceil(4 * sigma)
    g = np.exp(-np.arange(-r, r + 1) ** 2 / (2.0 * sigma * sigma))
    g /= g.sum()
    outside = 1.0 - 2.0 * np.cumsum(g[r:]) + g[r]  # the weight beyond k px, k = 0 .. r
    k = int(np.argmax(outside < cut))
    return cv2.getGaussianKernel(2 * k + 1, sigma, cv2.CV_32F)[:, 0] if k else _NO_TAPS


def _pixel_on_print(alpha: np.ndarray, rng: np.random.Generator, tries: int = 64) -> Optional[tuple[int, int]]:
    """A random pixel (x, y) of ``alpha`` that is mostly print (coverage > 0.5), None if none is
    met in ``tries`` draws: rejection sampling, so a near marker's big box is not searched whole."""
    h, w = alpha.shape
    for _ in range(tries):
        x, y = int(rng.integers(w)), int(rng.integers(h))
        if alpha[y, x] > 0.5:
            return x, y
    return None


_MCU_PX = 16  # a JPEG macro block with 4:2:0 chroma, OpenCV's default


def jpeg_box(img: np.ndarray, quality: int, box: tuple[int, int, int, int]) -> None:
    """JPEG at ``quality`` in the blocks of ``img`` that ``box`` (x0, y0, x1, y1) touches, in place.

    Those pixels come out exactly as from a JPEG of the whole frame: the blocks are coded on
    their own, and the decoder's chroma upsampling, the one step that looks across a block
    edge, reads at most one chroma sample beyond it, so the image is coded with one more
    macro block all round and only the inner blocks are kept (a whole frame's JPEG of a noisy
    frame costs ~3 ms)."""
    h, w = img.shape[:2]
    m = _MCU_PX
    x0, y0 = max(0, box[0] // m * m), max(0, box[1] // m * m)
    x1, y1 = min(w, -(-box[2] // m) * m), min(h, -(-box[3] // m) * m)
    if x1 <= x0 or y1 <= y0:
        return
    cx0, cy0, cx1, cy1 = max(0, x0 - m), max(0, y0 - m), min(w, x1 + m), min(h, y1 + m)
    ok, buf = cv2.imencode(".jpg", img[cy0:cy1, cx0:cx1], [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    img[y0:y1, x0:x1] = cv2.imdecode(buf, cv2.IMREAD_COLOR)[y0 - cy0:y1 - cy0, x0 - cx0:x1 - cx0]


_NO_SHADOW = np.array([1.0, 1.0, 0.0, 1.0, 0.0, 0.0])
_NO_BLOB = np.zeros(4)
_NO_ALPHA = np.zeros((1, 1), np.float32)
_NO_TAPS = np.ones(1, np.float32)


def palette_config(cfg, look: PrintLook):
    """A copy of ``cfg`` whose marker colours are the print's (the renderer paints from them)."""
    import copy

    c2 = copy.deepcopy(cfg)
    for k, v in look.colours.items():
        setattr(c2.benchmark.colours, k, [float(x) for x in v])
    return c2


def detector_config(cfg, severity: float):
    """``cfg`` as a detector reading this simulator's frames needs it: the real-light camera
    model blurs light and encodes it with the sRGB curve (``camera.response`` "srgb"); the ideal
    renderer mixes and blurs levels, a camera whose levels follow the light ("linear").  The
    simulated camera is the one whose response counts, whatever the configured (real) one's."""
    response = "srgb" if severity > 0 else "linear"
    if cfg.camera.response == response:
        return cfg
    c2 = copy.deepcopy(cfg)
    c2.camera.response = response
    return c2


@dataclass
class SiteCamera:
    """One site's print, light and exposure time, as a closed-loop sim sees them for a whole run."""

    cfg: object  # the config with the print's colours (what the renderer paints)
    light: Light
    exposure_s: float  # shutter time: motion blur = image speed x this

    @staticmethod
    def of(cfg, seed: int, severity: Optional[float] = None) -> "SiteCamera":
        """``severity``: None takes ``cfg.sim.real_light``."""
        s = float(cfg.sim.real_light if severity is None else severity)
        rng = np.random.default_rng([int(seed), 21])
        look = PrintLook.of(cfg.benchmark.colours, rng, s)
        light = Light.of(np.random.default_rng([int(seed), 22]), s, look.gloss)
        # a dimmer scene gets a longer shutter from the camera's auto exposure: 10-20 ms
        exposure_s = 0.01 * (1.0 + s * float(rng.uniform(0.0, 1.0)))
        return SiteCamera(palette_config(cfg, look) if s > 0 else cfg, light, exposure_s)

    def blur_px(self, image_rate_rad_s: float, kx_px: float) -> float:
        """Horizontal motion blur of a camera turning at ``image_rate_rad_s`` during the exposure."""
        return abs(image_rate_rad_s) * kx_px * self.exposure_s

"""Image nuisances for the renderer, all seeded: lighting, colour cast, gamma,
motion and defocus blur, sensor noise, JPEG compression."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from vdock.sim.light_kernels import add_noise, noise_bank


def box_kernel(length_px: float) -> np.ndarray:
    """A horizontal box of ``length_px`` centred on the pixel, area-sampled: (1, 2m+1) taps.

    Centred, so a blur moves no edge: an even-length box of whole taps (the
    obvious ``np.ones(n) / n``) would shift the image by half a pixel.
    """
    half = 0.5 * float(length_px)
    m = int(np.ceil(half - 0.5))
    x = np.arange(-m, m + 1, dtype=np.float64)
    w = np.clip(np.minimum(x + 0.5, half) - np.maximum(x - 0.5, -half), 0.0, None)
    return (w / w.sum()).astype(np.float32).reshape(1, -1)


@dataclass
class Nuisance:
    gain: float = 1.0  # overall lighting
    cast_bgr: tuple[float, float, float] = (1.0, 1.0, 1.0)  # per-channel colour cast
    gamma: float = 1.0  # output = 255 * (x/255) ** gamma
    motion_blur_px: float = 0.0  # horizontal motion blur length
    defocus_sigma_px: float = 0.0  # Gaussian defocus
    noise_sigma: float = 0.0  # additive Gaussian sensor noise, in 8-bit levels
    jpeg_quality: int = 0  # 0 = no compression
    seed: int = 0

    @staticmethod
    def clean() -> "Nuisance":
        return Nuisance()

    @staticmethod
    def random(rng: np.random.Generator, strength: float = 1.0) -> "Nuisance":
        """Plausible indoor/outdoor camera conditions; ``strength`` 0..1 scales them."""
        s = strength
        cast = tuple(float(1.0 + s * rng.uniform(-0.12, 0.12)) for _ in range(3))
        return Nuisance(
            gain=float(np.exp(s * rng.uniform(np.log(0.55), np.log(1.25)))),
            cast_bgr=cast,  # type: ignore[arg-type]
            gamma=float(np.exp(s * rng.uniform(-0.25, 0.25))),
            motion_blur_px=float(s * rng.choice([0.0, 0.0, rng.uniform(0, 3.0)])),
            defocus_sigma_px=float(s * rng.choice([0.0, rng.uniform(0, 0.9)])),
            noise_sigma=float(s * rng.uniform(0.5, 4.0)),
            jpeg_quality=int(rng.choice([0, 0, int(rng.uniform(60, 95))])) if s > 0 else 0,
            seed=int(rng.integers(0, 2**31 - 1)),
        )

    def apply(self, img: np.ndarray) -> np.ndarray:
        """Return a new uint8 BGR image with the nuisances applied.

        Gain, cast and gamma are pointwise, so they are one per-channel lookup table;
        the noise is read from the fixed bank of normals at places drawn by ``seed``
        (:func:`vdock.sim.light_kernels.add_noise`: fast and repeatable).
        """
        x = np.arange(256, dtype=np.float64)
        lut = np.empty((256, 1, 3), np.uint8)
        for c in range(3):
            y = np.clip(x * self.gain * self.cast_bgr[c] / 255.0, 0.0, 1.0) ** self.gamma
            lut[:, 0, c] = np.clip(255.0 * y + 0.5, 0, 255).astype(np.uint8)
        out = cv2.LUT(img, lut)
        if self.motion_blur_px >= 0.5:
            out = cv2.filter2D(out, -1, box_kernel(self.motion_blur_px), borderType=cv2.BORDER_REPLICATE)
        if self.defocus_sigma_px > 0.05:
            out = cv2.GaussianBlur(out, (0, 0), self.defocus_sigma_px)
        if self.noise_sigma > 0:
            add_noise(out.reshape(out.shape[0], -1), noise_bank(), int(self.seed) & 0x7FFFFFFF, float(self.noise_sigma))
        if self.jpeg_quality:
            ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(self.jpeg_quality)])
            out = cv2.imdecode(buf, cv2.IMREAD_COLOR)
        return out

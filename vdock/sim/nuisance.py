"""Image nuisances for the renderer, all seeded: lighting, colour cast, gamma,
motion and defocus blur, sensor noise, JPEG compression."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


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
        """Return a new uint8 BGR image with the nuisances applied (in place where possible)."""
        out = img.astype(np.float32)
        scale = np.array(self.cast_bgr, np.float32) * self.gain
        if not np.allclose(scale, 1.0):
            out *= scale
        if self.gamma != 1.0:
            np.clip(out, 0, 255, out=out)
            out = 255.0 * np.power(out / 255.0, self.gamma, dtype=np.float32)
        if self.motion_blur_px >= 0.5:
            n = max(1, int(round(self.motion_blur_px)))
            k = np.ones((1, n), np.float32) / n
            out = cv2.filter2D(out, -1, k, borderType=cv2.BORDER_REPLICATE)
        if self.defocus_sigma_px > 0.05:
            out = cv2.GaussianBlur(out, (0, 0), self.defocus_sigma_px)
        if self.noise_sigma > 0:
            rng = np.random.default_rng(self.seed)
            out += rng.normal(0.0, self.noise_sigma, out.shape).astype(np.float32)
        res = np.clip(out + 0.5, 0, 255).astype(np.uint8)
        if self.jpeg_quality:
            ok, buf = cv2.imencode(".jpg", res, [cv2.IMWRITE_JPEG_QUALITY, int(self.jpeg_quality)])
            res = cv2.imdecode(buf, cv2.IMREAD_COLOR)
        return res

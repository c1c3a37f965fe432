"""Sensor realism: exposure changes, slight blur, noise, JPEG compression (a cheap robot camera)."""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class SensorModel:
    exposure: tuple[float, float] = (0.8, 1.25)     # gain on linear intensity
    blur: tuple[float, float] = (0.0, 0.9)          # Gaussian sigma, pixels
    noise: tuple[float, float] = (1.0, 4.0)         # Gaussian sigma, 8-bit levels (x2 at night)
    jpeg_quality: tuple[int, int] = (70, 95)

    def apply(self, rgb: np.ndarray, rng: np.random.Generator, night: bool = False) -> bytes:
        """RGB uint8 [H, W, 3] -> JPEG bytes of the degraded image."""
        gain = rng.uniform(*self.exposure) * (rng.uniform(1.2, 1.8) if night else 1.0)
        # Exposure and a camera's gamma as one lookup table (auto-exposure never quite settles).
        lut = np.clip(255.0 * np.power(np.arange(256) / 255.0, 1.0 / 1.1) * gain, 0, 255)
        img = cv2.LUT(rgb, lut.astype(np.uint8)).astype(np.float32)
        sigma = rng.uniform(*self.blur)
        if sigma > 0.3:
            img = cv2.GaussianBlur(img, (0, 0), sigma)
        noise = rng.uniform(*self.noise) * (2.0 if night else 1.0)
        img += rng.standard_normal(img.shape, dtype=np.float32) * np.float32(noise)
        out = np.clip(img, 0, 255).astype(np.uint8)
        quality = int(rng.integers(self.jpeg_quality[0], self.jpeg_quality[1] + 1))
        ok, buf = cv2.imencode(".jpg", cv2.cvtColor(out, cv2.COLOR_RGB2BGR),
                               [cv2.IMWRITE_JPEG_QUALITY, quality])
        if not ok:
            raise RuntimeError("OpenCV could not encode a JPEG")
        return buf.tobytes()

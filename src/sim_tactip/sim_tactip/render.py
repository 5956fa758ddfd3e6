"""Camera images of the markers: bright pins on dark gel in a circular aperture.

The static part (uneven LED-ring lighting, vignetting, the aperture) is
computed once; a frame draws the pins anti-aliased at sub-pixel positions,
blurs them (optics), adds the lighting and sensor noise taken from a seeded
bank of noise frames at a random offset (fresh noise per frame at a fraction
of the cost of drawing it).
"""
from __future__ import annotations

import cv2
import numpy as np

from .skin import IMAGE_HEIGHT, IMAGE_WIDTH

SUBPIXEL_BITS = 4
NOISE_BANK = 4
NOISE_PAD = 64


class Renderer:
    """640x480 mono8 frames from marker pixel positions."""

    def __init__(self, marker_radius_px: np.ndarray, seed: int = 0, aperture_px: float = 236.0,
                 gel_level: float = 38.0, rim_gain: float = 30.0, pin_level: float = 215.0,
                 blur_sigma_px: float = 1.1, noise_sigma: float = 3.0):
        self.marker_radius_px = np.asarray(marker_radius_px, dtype=np.float64)
        self.blur_sigma_px = blur_sigma_px
        self.pin_level = pin_level
        self._rng = np.random.default_rng(seed)
        v, u = np.mgrid[0:IMAGE_HEIGHT, 0:IMAGE_WIDTH].astype(np.float64)
        cx, cy = IMAGE_WIDTH / 2, IMAGE_HEIGHT / 2
        r = np.hypot(u - cx, v - cy) / aperture_px
        # LED ring at the rim: brighter towards the edge and on one side.
        light = gel_level + rim_gain * r ** 2 + 8.0 * (u - cx) / aperture_px
        edge = np.clip((1.0 - r) * aperture_px / 3.0, 0.0, 1.0)   # soft aperture edge
        self.background = np.clip(6.0 + (light - 6.0) * edge, 0, 255).astype(np.uint8)
        #: Pin brightness also follows the lighting (dimmer at the centre).
        self.pin_gain = np.clip(0.75 + 0.25 * r, 0, 1.0)
        self._noise = self._rng.normal(0.0, noise_sigma, (NOISE_BANK, IMAGE_HEIGHT,
                                                          IMAGE_WIDTH + NOISE_PAD))
        self._noise = np.round(self._noise).astype(np.int16)
        self._canvas = np.zeros((IMAGE_HEIGHT, IMAGE_WIDTH), np.uint8)

    def render(self, positions: np.ndarray) -> np.ndarray:
        """A (480, 640) uint8 frame with pins centred at ``positions`` ((N, 2) u, v px)."""
        positions = np.asarray(positions, dtype=np.float64)
        canvas = self._canvas
        canvas[:] = 0
        scale = 1 << SUBPIXEL_BITS
        for (u, v), radius in zip(positions, self.marker_radius_px):
            if not (np.isfinite(u) and np.isfinite(v)):
                continue
            iu, iv = int(round(u)), int(round(v))
            if not (0 <= iu < IMAGE_WIDTH and 0 <= iv < IMAGE_HEIGHT):
                continue
            level = int(self.pin_level * self.pin_gain[iv, iu])
            cv2.circle(canvas, (int(round(u * scale)), int(round(v * scale))),
                       int(round(radius * scale)), level, -1, cv2.LINE_AA, SUBPIXEL_BITS)
        blurred = cv2.GaussianBlur(canvas, (0, 0), self.blur_sigma_px)
        frame = cv2.add(blurred, self.background)
        bank = int(self._rng.integers(NOISE_BANK))
        offset = int(self._rng.integers(NOISE_PAD))
        noise = self._noise[bank, :, offset:offset + IMAGE_WIDTH]
        return cv2.add(frame, noise, dtype=cv2.CV_8U)

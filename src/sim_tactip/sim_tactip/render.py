"""Camera images of the markers: bright pins on dark gel in a circular aperture.

The static part (uneven LED-ring lighting, vignetting, the aperture) is
computed once; a frame draws the pins at sub-pixel positions (4 fractional bits),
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

    def __init__(
        self,
        marker_radius_px: np.ndarray,
        seed: int = 0,
        aperture_px: float = 236.0,
        gel_level: float = 38.0,
        rim_gain: float = 30.0,
        pin_level: float = 215.0,
        blur_sigma_px: float = 1.1,
        noise_sigma: float = 3.0,
    ):
        self.marker_radius_px = np.asarray(marker_radius_px, dtype=np.float64)
        self.blur_sigma_px = blur_sigma_px
        self.pin_level = pin_level
        self._rng = np.random.default_rng(seed)
        v, u = np.mgrid[0:IMAGE_HEIGHT, 0:IMAGE_WIDTH].astype(np.float64)
        cx, cy = IMAGE_WIDTH / 2, IMAGE_HEIGHT / 2
        r = np.hypot(u - cx, v - cy) / aperture_px
        # LED ring at the rim: brighter towards the edge and on one side.
        light = gel_level + rim_gain * r**2 + 8.0 * (u - cx) / aperture_px
        edge = np.clip((1.0 - r) * aperture_px / 3.0, 0.0, 1.0)  # soft aperture edge
        self.background = np.clip(6.0 + (light - 6.0) * edge, 0, 255).astype(np.uint8)
        #: Pin brightness also follows the lighting (dimmer at the centre).
        self.pin_gain = np.clip(0.75 + 0.25 * r, 0, 1.0)
        noise = np.round(
            self._rng.normal(0.0, noise_sigma, (NOISE_BANK, IMAGE_HEIGHT, IMAGE_WIDTH + NOISE_PAD))
        )
        # Split into saturating uint8 add/subtract layers: much cheaper than a signed add.
        self._noise_up = np.clip(noise, 0, 255).astype(np.uint8)
        self._noise_down = np.clip(-noise, 0, 255).astype(np.uint8)
        self._canvas = np.zeros((IMAGE_HEIGHT, IMAGE_WIDTH), np.uint8)
        self._radius_fixed = np.round(self.marker_radius_px * (1 << SUBPIXEL_BITS)).astype(int)

    def render(self, positions: np.ndarray) -> np.ndarray:
        """A (480, 640) uint8 frame with pins centred at ``positions`` ((N, 2) u, v px)."""
        positions = np.asarray(positions, dtype=np.float64)
        canvas = self._canvas
        canvas[:] = 0
        centres = np.round(positions * (1 << SUBPIXEL_BITS))
        pixel = np.round(positions)
        visible = (
            np.isfinite(positions).all(axis=1)
            & (pixel[:, 0] >= 0)
            & (pixel[:, 0] < IMAGE_WIDTH)
            & (pixel[:, 1] >= 0)
            & (pixel[:, 1] < IMAGE_HEIGHT)
        )
        index = np.flatnonzero(visible)
        rows, cols = pixel[index, 1].astype(int), pixel[index, 0].astype(int)
        levels = (self.pin_level * self.pin_gain[rows, cols]).astype(int)
        for i, level in zip(index.tolist(), levels.tolist(), strict=True):
            cv2.circle(
                canvas,
                (int(centres[i, 0]), int(centres[i, 1])),
                int(self._radius_fixed[i]),
                level,
                -1,
                cv2.LINE_8,
                SUBPIXEL_BITS,
            )
        frame = cv2.add(cv2.GaussianBlur(canvas, (5, 5), self.blur_sigma_px), self.background)
        bank = int(self._rng.integers(NOISE_BANK))
        offset = int(self._rng.integers(NOISE_PAD))
        frame = cv2.add(frame, self._noise_up[bank, :, offset : offset + IMAGE_WIDTH])
        return cv2.subtract(frame, self._noise_down[bank, :, offset : offset + IMAGE_WIDTH])

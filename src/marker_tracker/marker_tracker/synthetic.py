"""Synthetic TacTip frames with known marker centres, for tests and benchmarks.

``hex_lattice`` lays out pins in the canonical order of ``ordering`` (centre,
then hexagonal rings walked counter-clockwise on screen from the +x corner), built by
walking the rings, independently of the sorting code it is used to test.
``render`` draws anti-aliased discs (exact sub-pixel centres) with blur, noise
and gain. ``realistic_frame`` imitates a real TacTip image: bright pins on dark
gel, LED-ring lighting that brightens towards the rim and is uneven across the
tip, a glare crescent at the rim, a dark housing outside the tip, and pins
smaller and dimmer near the edge where the dome foreshortens them.
"""

from __future__ import annotations

import cv2
import numpy as np


def hex_lattice(n_markers: int, spacing: float = 1.0) -> np.ndarray:
    """(n, 2) pin offsets from the centre pin, canonical order, image axes (y down)."""
    directions = np.array([[np.cos(a), -np.sin(a)] for a in np.deg2rad(np.arange(0, 360, 60))])
    points = [np.zeros(2)]
    ring = 0
    while len(points) < n_markers:
        ring += 1
        for side in range(6):
            start, end = ring * directions[side], ring * directions[(side + 1) % 6]
            for j in range(ring):
                points.append(start + (end - start) * j / ring)
    return np.array(points[:n_markers]) * spacing


def dome_positions(
    n_markers: int,
    centre=(320.0, 240.0),
    spacing: float = 28.0,
    dome_radius: float = 200.0,
    rotation_deg: float = 0.0,
) -> np.ndarray:
    """Pins on a hemispherical tip seen from inside: the flat lattice wrapped on the dome."""
    flat = hex_lattice(n_markers, spacing)
    c, s = np.cos(np.deg2rad(rotation_deg)), np.sin(np.deg2rad(rotation_deg))
    flat = flat @ np.array([[c, s], [-s, c]])
    r = np.hypot(*flat.T)
    scale = np.where(
        r > 0,
        dome_radius * np.sin(np.minimum(r / dome_radius, np.pi / 2)) / np.maximum(r, 1e-12),
        1.0,
    )
    return np.asarray(centre) + flat * scale[:, None]


def render(
    positions: np.ndarray,
    shape=(480, 640),
    radius=4.0,
    amplitude=180.0,
    background=30.0,
    blur_sigma: float = 0.8,
    noise_sigma: float = 2.0,
    gain: float = 1.0,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """A mono8 frame of bright discs centred exactly at ``positions`` ((n, 2) px, x, y).

    ``radius`` and ``amplitude`` are scalars or per-pin arrays; ``background`` a
    scalar or an image; ``gain`` scales the whole frame (brightness drift).
    """
    positions = np.asarray(positions, dtype=np.float64)
    n = len(positions)
    radius = np.broadcast_to(np.asarray(radius, dtype=np.float64), (n,))
    amplitude = np.broadcast_to(np.asarray(amplitude, dtype=np.float64), (n,))
    canvas = np.zeros(shape, np.float32)
    canvas += np.asarray(background, dtype=np.float32)
    half = int(np.ceil(radius.max() + 2)) if n else 0
    offsets = np.arange(-half, half + 1)
    height, width = shape
    for (x, y), r, a in zip(positions, radius, amplitude, strict=True):
        ix, iy = int(np.floor(x)), int(np.floor(y))
        xs, ys = ix + offsets, iy + offsets
        xin, yin = (xs >= 0) & (xs < width), (ys >= 0) & (ys < height)
        if not xin.any() or not yin.any():
            continue
        d = np.hypot(xs[None, xin] - x, ys[yin, None] - y)
        canvas[ys[yin][0] : ys[yin][-1] + 1, xs[xin][0] : xs[xin][-1] + 1] += a * np.clip(
            r + 0.5 - d, 0.0, 1.0
        )
    if blur_sigma > 0:
        canvas = cv2.GaussianBlur(canvas, (0, 0), blur_sigma)
    canvas *= gain
    if noise_sigma > 0:
        rng = rng if rng is not None else np.random.default_rng()
        canvas += rng.normal(0.0, noise_sigma, canvas.shape).astype(np.float32)
    return np.clip(canvas + 0.5, 0, 255).astype(np.uint8)


def realistic_frame(
    n_markers: int = 127,
    shape=(480, 640),
    rng: np.random.Generator | None = None,
    positions: np.ndarray | None = None,
    tip_radius: float = 200.0,
    glare: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """A frame like a real TacTip's; returns (image, true pin centres (n, 2))."""
    rng = rng if rng is not None else np.random.default_rng(0)
    height, width = shape
    centre = np.array([width / 2.0 - 6.0, height / 2.0 + 4.0])
    if positions is None:
        positions = dome_positions(
            n_markers, centre, spacing=33.0, dome_radius=205.0, rotation_deg=3.0
        )
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    r = np.hypot(xx - centre[0], yy - centre[1]) / tip_radius
    gel = 18.0 + 45.0 * np.clip(r, 0, 1) ** 4 + 14.0 * (xx - centre[0]) / tip_radius
    background = np.where(r < 1.0, gel, 6.0).astype(np.float32)
    if glare:
        angle = np.degrees(np.arctan2(yy - centre[1], xx - centre[0]))
        band = np.exp(-(((r - 0.97) * tip_radius / 5.0) ** 2)) * (np.abs(angle + 40.0) < 35.0)
        background += (200.0 * band).astype(np.float32)
        background = cv2.GaussianBlur(background, (0, 0), 2.0)
    rho = np.hypot(*(positions - centre).T) / tip_radius
    radius = 5.0 - 2.2 * rho**2
    amplitude = 170.0 - 100.0 * rho**2
    image = render(
        positions, shape, radius, amplitude, background, blur_sigma=1.2, noise_sigma=3.0, rng=rng
    )
    return image, positions

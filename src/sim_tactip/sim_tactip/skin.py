"""The soft tip: marker layout, camera projection, and indentation -> marker displacement.

Sensor frame: origin at the tip's apex (lowest point of the undeformed
hemisphere), z up along the tip axis, x/y rotated by the sensor yaw theta
from the work frame's x/y. Skin points are addressed by their horizontal
offset (a, b) from the apex in the sensor frame.

Model (all linear in the indentation, so a tap is one matrix product):
1. The stimulus surface under the tip is dilated by a disk of radius
   ``conform_radius``: the skin cannot wrap features sharper than that, so
   sharp ridges look alike to it (aliasing property 5).
2. Indentation delta(a, b) = how far that surface rises into the undeformed
   skin, measured along the skin normal, on a grid of skin points.
3. Markers (pins on the inner skin) move tangentially away from where the skin
   is pressed, as the incompressible gel flows out from under the contact:
   u_i = L * grad(G_sigma * delta) at the marker, with G_sigma a Gaussian of
   width ``spread_sigma`` (the pins' lateral coupling) and gain
   ``tangential_gain`` L; they also move inward by c * (G_sigma * delta).
4. Both are projected into the image by the camera model (linearised at the
   marker's rest position), giving pixel displacements.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

IMAGE_WIDTH = 640
IMAGE_HEIGHT = 480


@dataclass(frozen=True)
class SkinModel:
    """Parameters of the soft-tip model (metres unless stated)."""

    tip_radius: float = 0.020
    marker_pitch: float = 0.003
    marker_rings: int = 6
    marker_inner_radius: float = 0.017  # pins' tips lie 3 mm inside the outer skin
    marker_radius: float = 0.00045  # radius of a pin's white tip
    camera_height: float = 0.010  # camera above the hemisphere's centre, on its axis
    focal_px: float = 310.0  # pinhole focal length (px)
    conform_radius: float = 0.002  # smallest radius the skin wraps around
    spread_sigma: float = 0.0025  # lateral coupling of the pins
    tangential_gain: float = 0.0035  # L: tangential marker motion per unit indentation slope
    inward_gain: float = 0.6  # c: inward marker motion per unit smoothed indentation
    grid_step: float = 0.0005  # skin sample spacing
    grid_half: float = 0.016  # skin samples cover |a|, |b| <= this
    irregularity_px: float = 0.8  # fixed per-sensor scatter of rest positions (px)
    sensor_seed: int = 1  # seed of that fixed scatter: a property of the sensor

    @property
    def n_markers(self) -> int:
        return 1 + 3 * self.marker_rings * (self.marker_rings + 1)


def hex_layout(pitch: float, rings: int) -> np.ndarray:
    """Marker (s_x, s_y) on the skin in arc length, canonical order.

    Index 0 is the centre, then ring 1 (6 markers), ring 2 (12), ...; within a
    ring, start at the corner on the sensor's +x axis and go counter-clockwise
    (towards +y) round the hexagon.
    """
    points = [(0.0, 0.0)]
    corners = [(math.cos(math.pi / 3 * j), math.sin(math.pi / 3 * j)) for j in range(7)]
    for ring in range(1, rings + 1):
        for side in range(6):
            (x0, y0), (x1, y1) = corners[side], corners[side + 1]
            for step in range(ring):
                t = step / ring
                points.append(
                    (ring * pitch * (x0 + t * (x1 - x0)), ring * pitch * (y0 + t * (y1 - y0)))
                )
    return np.asarray(points)


class SkinGeometry:
    """Marker positions, the camera, and the linear indentation -> pixels operator."""

    def __init__(self, model: SkinModel = SkinModel()):
        self.model = m = model
        arc = hex_layout(m.marker_pitch, m.marker_rings)
        s = np.hypot(arc[:, 0], arc[:, 1])
        phi = np.arctan2(arc[:, 1], arc[:, 0])
        #: Marker anchors: horizontal offset (a, b) from the apex, sensor frame (m).
        self.anchors = np.column_stack(
            [
                m.tip_radius * np.sin(s / m.tip_radius) * np.cos(phi),
                m.tip_radius * np.sin(s / m.tip_radius) * np.sin(phi),
            ]
        )
        ideal = self.project(self.anchors)
        scatter = np.random.default_rng(m.sensor_seed).normal(0, m.irregularity_px, ideal.shape)
        #: No-contact marker pixel positions (u, v).
        self.reference = ideal + scatter
        ticks = np.arange(-m.grid_half, m.grid_half + m.grid_step / 2, m.grid_step)
        a, b = np.meshgrid(ticks, ticks, indexing='ij')
        inside = a**2 + b**2 < (0.999 * m.tip_radius) ** 2
        #: Skin sample points (G, 2) in the sensor frame.
        self.grid = np.column_stack([a[inside], b[inside]])
        rho2 = (self.grid**2).sum(axis=1)
        #: Height of each undeformed skin sample above the apex (m).
        self.grid_rise = m.tip_radius - np.sqrt(m.tip_radius**2 - rho2)
        #: Cosine between the skin normal and the vertical at each sample.
        self.grid_cos = np.sqrt(m.tip_radius**2 - rho2) / m.tip_radius
        self.operator = self._operator()

    def marker_point(self, anchors: np.ndarray, inner_radius: float | None = None) -> np.ndarray:
        """3D pin-tip positions (sensor frame, origin at the hemisphere's centre)."""
        m = self.model
        radius = m.marker_inner_radius if inner_radius is None else inner_radius
        sin_psi = np.hypot(anchors[:, 0], anchors[:, 1]) / m.tip_radius
        cos_psi = np.sqrt(np.clip(1 - sin_psi**2, 0, 1))
        scale = radius / m.tip_radius
        return np.column_stack([anchors[:, 0] * scale, anchors[:, 1] * scale, -radius * cos_psi])

    def project(self, anchors: np.ndarray, inner_radius: float | None = None) -> np.ndarray:
        """Pixel (u, v) of pins anchored at ``anchors``: camera looks down the tip axis.

        Image u runs along sensor +x, v along sensor -y (a right-handed camera
        looking down), principal point at the image centre.
        """
        m = self.model
        points = self.marker_point(anchors, inner_radius)
        depth = m.camera_height - points[:, 2]
        return np.column_stack(
            [
                IMAGE_WIDTH / 2 + m.focal_px * points[:, 0] / depth,
                IMAGE_HEIGHT / 2 - m.focal_px * points[:, 1] / depth,
            ]
        )

    def marker_radius_px(self) -> np.ndarray:
        """Apparent radius (px) of each pin tip, from its distance to the camera."""
        m = self.model
        depth = m.camera_height - self.marker_point(self.anchors)[:, 2]
        return m.focal_px * m.marker_radius / depth

    def _operator(self) -> np.ndarray:
        """(G, 2 * n_markers) matrix: indentation samples (m) -> pixel displacements."""
        m = self.model
        eps = 1e-6
        jac_a = (self.project(self.anchors + [eps, 0]) - self.project(self.anchors - [eps, 0])) / (
            2 * eps
        )
        jac_b = (self.project(self.anchors + [0, eps]) - self.project(self.anchors - [0, eps])) / (
            2 * eps
        )
        jac_r = (
            self.project(self.anchors, m.marker_inner_radius + eps)
            - self.project(self.anchors, m.marker_inner_radius - eps)
        ) / (2 * eps)
        diff = self.anchors[:, None, :] - self.grid[None, :, :]  # (M, G, 2)
        sigma2 = m.spread_sigma**2
        weight = np.exp(-(diff**2).sum(axis=2) / (2 * sigma2)) / (2 * math.pi * sigma2)
        weight *= m.grid_step**2
        # u = L * sum_j (d_ij / sigma^2) G_ij delta_j: away from the pressed skin.
        tangential = m.tangential_gain * diff / sigma2 * weight[:, :, None]  # (M, G, 2)
        inward = m.inward_gain * weight  # (M, G)
        pixels = (
            jac_a[:, None, :] * tangential[:, :, 0:1]
            + jac_b[:, None, :] * tangential[:, :, 1:2]
            - jac_r[:, None, :] * inward[:, :, None]
        )  # (M, G, 2)
        return np.ascontiguousarray(
            pixels.transpose(1, 0, 2).reshape(len(self.grid), -1), dtype=np.float32
        )

    def indentation(self, surface: np.ndarray, apex_z) -> np.ndarray:
        """Normal indentation (m) of each skin sample from the (conformed) surface height under it.

        ``surface``: (..., G) height of the surface under each sample; ``apex_z``
        broadcasts against its leading axes.
        """
        skin_z = np.asarray(apex_z)[..., None] + self.grid_rise
        return np.maximum(surface - skin_z, 0.0) * self.grid_cos

    def displacement(self, indentation: np.ndarray) -> np.ndarray:
        """(N, 2 * n_markers) pixel displacements (x0, y0, x1, y1, ...) for (N, G) indentations."""
        return np.asarray(indentation, dtype=np.float32) @ self.operator


def conform(heights: np.ndarray, step: float, radius: float) -> np.ndarray:
    """Surface as the skin feels it: a height profile dilated by a disk of ``radius``.

    h'(x) = max_|u|<=radius h(x + u) + sqrt(radius^2 - u^2) - radius, on a
    regular grid of spacing ``step`` (last axis). Flat surfaces are unchanged;
    crests sharper than the radius are rounded to it.
    """
    heights = np.asarray(heights, dtype=np.float64)
    reach = int(radius // step)
    if reach == 0:
        return heights.copy()
    padded = np.pad(
        heights, [(0, 0)] * (heights.ndim - 1) + [(reach, reach)], constant_values=-np.inf
    )
    out = np.full(heights.shape, -np.inf)
    n = heights.shape[-1]
    for shift in range(-reach, reach + 1):
        lift = math.sqrt(max(radius**2 - (shift * step) ** 2, 0.0)) - radius
        np.maximum(out, padded[..., reach + shift : reach + shift + n] + lift, out=out)
    return out

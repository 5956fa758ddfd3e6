"""The simulated stimulus plate: generated meshes and the PyBullet world.

The plate's layout (crest positions, radii, LROC labels, blocks) is
``tactile_common.plate``; this module adds the simulated tip's settings and
the geometry PyBullet needs. Each stimulus is generated here as a triangle
mesh (a prism along y whose cross-section is a circular crest arc of radius
r_k, tangent straight flanks, clipped to the stimulus block) and loaded into
PyBullet as a static concave mesh. Everything the tip model knows about the
stimuli comes from PyBullet queries against these meshes: batched vertical ray
tests for the surface height, closest points between a kinematic tip sphere and
the stimuli for contact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pybullet
from tactile_common.plate import N_STIMULI, Plate, PlateError

#: Ray tests per rayTestBatch call (PyBullet's batch limit is 16384).
RAY_BATCH = 16384
#: Where the tip sphere waits between contact queries (far above the plate).
TIP_PARKING = [0.0, 0.0, 10.0]

#: A scene file or value is invalid (the plate's error: one type to catch).
SceneError = PlateError


@dataclass(frozen=True)
class SceneConfig(Plate):
    """The plate (tactile_common.plate) plus the simulated tip, in metres and radians."""

    tip_radius: float = 0.020
    marker_pitch: float = 0.003
    marker_rings: int = 6
    initial_pose: dict = field(
        default_factory=lambda: {'x': 0.0, 'y': 0.0, 'z': 0.030, 'theta': 0.0}
    )

    SECTIONS = ('scene', 'sensor')


def ridge_section(config: SceneConfig, stimulus: int, arc_tolerance: float = 2e-6) -> np.ndarray:
    """Convex cross-section (x, z) of stimulus k, x relative to its crest.

    Crest arc of radius r, straight flanks tangent to it at ``flank_angle``
    down to the plate, all clipped to the block +/- half_width with vertical
    walls; stimulus 9 is a flat-topped block. The outline runs from the left
    end on the plate over the crest to the right end on the plate (the
    polygon closes along the plate).
    """
    k = config.check_stimulus(stimulus)
    half, top, base = config.stimulus_half_width, config.surface_z, config.plate_top_z
    radius = config.radii[k - 1]
    if radius == 0.0:
        return np.array([[-half, base], [-half, top], [half, top], [half, base]])
    alpha = config.flank_angle
    end = min(alpha, math.asin(min(1.0, half / radius)))
    if radius * (1 - math.cos(end)) > top - base:
        end = math.acos(1 - (top - base) / radius)
    step = math.acos(max(-1.0, 1 - arc_tolerance / radius))
    angles = np.linspace(-end, end, 2 * max(8, int(math.ceil(end / step))) + 1)
    arc = np.column_stack([radius * np.sin(angles), top - radius + radius * np.cos(angles)])
    x_end, z_end = arc[-1]
    if end < alpha - 1e-12:
        # The arc reaches the block wall or the plate before a flank would start.
        right = [[x_end, base]] if z_end > base + 1e-12 else []
    else:
        run = (z_end - base) / math.tan(alpha)
        if x_end + run <= half:
            right = [[x_end + run, base]]
        else:
            right = [[half, z_end - (half - x_end) * math.tan(alpha)], [half, base]]
    left = [[-x, z] for x, z in reversed(right)]
    return np.array(left + arc.tolist() + right)


def extrude(section: np.ndarray, length: float) -> tuple[np.ndarray, np.ndarray]:
    """Triangle mesh (vertices (V, 3), indices (T*3,)) of a convex section swept along y."""
    n = len(section)
    y0, y1 = -length / 2, length / 2
    vertices = np.concatenate(
        [
            np.column_stack([section[:, 0], np.full(n, y0), section[:, 1]]),
            np.column_stack([section[:, 0], np.full(n, y1), section[:, 1]]),
        ]
    )
    triangles = []
    for i in range(n):
        j = (i + 1) % n
        triangles += [(i, j, n + j), (i, n + j, n + i)]
    for i in range(1, n - 1):
        triangles += [(0, i + 1, i), (n, n + i, n + i + 1)]
    return vertices, np.asarray(triangles, dtype=np.int32).ravel()


class PyBulletScene:
    """A private PyBullet (DIRECT) world with the plate, the nine stimuli and a tip sphere."""

    def __init__(self, config: SceneConfig):
        self.config = config
        self.client = pybullet.connect(pybullet.DIRECT)
        c = config
        self.stimulus_bodies = {}
        plate_half = [(N_STIMULI // 2 + 1) * c.stimulus_spacing, c.ridge_length / 2 + 0.02, 0.005]
        plate = pybullet.createCollisionShape(
            pybullet.GEOM_BOX, halfExtents=plate_half, physicsClientId=self.client
        )
        self.plate_body = pybullet.createMultiBody(
            0,
            plate,
            basePosition=[0, 0, c.plate_top_z - plate_half[2]],
            physicsClientId=self.client,
        )
        for k in range(1, N_STIMULI + 1):
            vertices, indices = extrude(ridge_section(c, k), c.ridge_length)
            shape = pybullet.createCollisionShape(
                pybullet.GEOM_MESH,
                vertices=vertices.tolist(),
                indices=indices.tolist(),
                flags=pybullet.GEOM_FORCE_CONCAVE_TRIMESH,
                physicsClientId=self.client,
            )
            self.stimulus_bodies[k] = pybullet.createMultiBody(
                0, shape, basePosition=[c.crest_x(k), 0, 0], physicsClientId=self.client
            )
        tip = pybullet.createCollisionShape(
            pybullet.GEOM_SPHERE, radius=c.tip_radius, physicsClientId=self.client
        )
        self.tip_body = pybullet.createMultiBody(
            0, tip, basePosition=TIP_PARKING, physicsClientId=self.client
        )

    def surface_heights(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Height (m) of the first surface hit by a vertical ray at each (x, y).

        Rays that miss everything (off the plate) report -inf.
        """
        x = np.asarray(x, dtype=np.float64).ravel()
        y = np.broadcast_to(np.asarray(y, dtype=np.float64), x.shape).ravel()
        top = self.config.surface_z + 0.05
        bottom = self.config.plate_top_z - 0.02
        heights = np.full(x.shape, -np.inf)
        for start in range(0, len(x), RAY_BATCH):
            xs, ys = x[start : start + RAY_BATCH], y[start : start + RAY_BATCH]
            froms = np.column_stack([xs, ys, np.full(len(xs), top)]).tolist()
            tos = np.column_stack([xs, ys, np.full(len(xs), bottom)]).tolist()
            hits = pybullet.rayTestBatch(froms, tos, numThreads=1, physicsClientId=self.client)
            for i, hit in enumerate(hits):
                if hit[0] >= 0:
                    heights[start + i] = hit[3][2]
        return heights

    def tip_penetration(self, centre) -> float:
        """Deepest interpenetration (m, >= 0) of the undeformed tip sphere at ``centre``."""
        pybullet.resetBasePositionAndOrientation(
            self.tip_body, list(centre), [0, 0, 0, 1], physicsClientId=self.client
        )
        deepest = 0.0
        for body in [self.plate_body, *self.stimulus_bodies.values()]:
            for point in pybullet.getClosestPoints(
                self.tip_body, body, distance=0.0, physicsClientId=self.client
            ):
                deepest = max(deepest, -point[8])
        # Park the sphere out of the way of the height rays.
        pybullet.resetBasePositionAndOrientation(
            self.tip_body, TIP_PARKING, [0, 0, 0, 1], physicsClientId=self.client
        )
        return deepest

    def close(self) -> None:
        if self.client is not None and pybullet.isConnected(self.client):
            pybullet.disconnect(self.client)
        self.client = None

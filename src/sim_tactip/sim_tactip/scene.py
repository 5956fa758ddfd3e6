"""The simulated stimulus plate: configuration, generated meshes, PyBullet world.

Nine ridged stimuli stand on a plate; stimulus k's crest runs along y at
x = (k - 5) * spacing, crest height ``surface_z`` (work frame, metres).
Each stimulus is generated here as a triangle mesh (a prism along y whose
cross-section is a circular crest arc of radius r_k, tangent straight flanks,
clipped to the stimulus block) and loaded into PyBullet as a static concave
mesh. Everything the tip model knows about the stimuli comes from PyBullet
queries against these meshes: batched vertical ray tests for the surface
height, closest points between a kinematic tip sphere and the stimuli for
contact.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pybullet
import yaml

N_STIMULI = 9
#: Ray tests per rayTestBatch call (PyBullet's batch limit is 16384).
RAY_BATCH = 16384
#: Where the tip sphere waits between contact queries (far above the plate).
TIP_PARKING = [0.0, 0.0, 10.0]


class SceneError(ValueError):
    """A scene file or value is invalid."""


def default_scene_path() -> Path:
    """tactile_ws/params/sim_scene.yaml of this workspace."""
    root = os.environ.get('TACTILE_WS_ROOT')
    if root and (Path(root) / 'tactile_ws/params/sim_scene.yaml').exists():
        return Path(root) / 'tactile_ws/params/sim_scene.yaml'
    return Path(__file__).resolve().parents[3] / 'tactile_ws/params/sim_scene.yaml'


@dataclass(frozen=True)
class SceneConfig:
    """Geometry of the plate and the tip, in metres and radians."""

    plate_top_z: float = 0.0
    surface_z: float = 0.010
    stimulus_spacing: float = 0.070
    stimulus_half_width: float = 0.030
    ridge_length: float = 0.200
    flank_angle: float = math.radians(60.0)
    radii: tuple = (0.00005, 0.00125, 0.0025, 0.005, 0.010, 0.020, 0.040, 0.080, 0.0)
    tip_radius: float = 0.020
    marker_pitch: float = 0.003
    marker_rings: int = 6
    initial_pose: dict = field(
        default_factory=lambda: {'x': 0.0, 'y': 0.0, 'z': 0.030, 'theta': 0.0}
    )

    def __post_init__(self):
        if len(self.radii) != N_STIMULI:
            raise SceneError(f'scene needs {N_STIMULI} radii, got {len(self.radii)}')
        if self.radii[-1] != 0.0 or any(r <= 0 for r in self.radii[:-1]):
            raise SceneError('radii 1..8 must be positive and stimulus 9 flat (0)')
        if not all(a < b for a, b in zip(self.radii[1:-2], self.radii[2:-1], strict=True)):
            raise SceneError('radii of stimuli 2..8 must increase')
        if self.surface_z <= self.plate_top_z:
            raise SceneError('surface_z must be above plate_top_z')
        if not 0 < self.flank_angle < math.pi / 2:
            raise SceneError('flank_angle must be in (0, 90) deg')

    @classmethod
    def load(cls, path=None) -> SceneConfig:
        """Read the ``scene`` and ``sensor`` sections of a scene YAML file."""
        path = Path(path) if path is not None else default_scene_path()
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except (OSError, yaml.YAMLError) as error:
            raise SceneError(f'cannot read scene file {path}: {error}') from error
        values = {**data.get('scene', {}), **data.get('sensor', {})}
        known = set(cls.__dataclass_fields__)
        unknown = set(values) - known
        if unknown:
            raise SceneError(f'{path}: unknown scene keys {sorted(unknown)}')
        if 'radii' in values:
            values['radii'] = tuple(float(r) for r in values['radii'])
        return cls(**values)

    @classmethod
    def resolve(cls, scene) -> SceneConfig:
        """A SceneConfig from None (default file), a path, a dict or a SceneConfig."""
        if scene is None:
            return cls.load()
        if isinstance(scene, SceneConfig):
            return scene
        if isinstance(scene, dict):
            return cls(**scene)
        return cls.load(scene)

    def check_stimulus(self, stimulus: int) -> int:
        if (
            isinstance(stimulus, bool)
            or int(stimulus) != stimulus
            or not 1 <= stimulus <= N_STIMULI
        ):
            raise SceneError(f'unknown stimulus {stimulus!r}: stimuli are 1..{N_STIMULI}')
        return int(stimulus)

    def crest_x(self, stimulus: int) -> float:
        """World x of stimulus k's crest line (m)."""
        return (self.check_stimulus(stimulus) - 5) * self.stimulus_spacing

    def lroc(self, stimulus: int) -> float:
        """LROC label: log10(radius / mm); 1 and 9 continue the equal spacing of 2..8."""
        k = self.check_stimulus(stimulus)
        step = math.log10(self.radii[2] / self.radii[1])
        if k == 1:
            return math.log10(self.radii[1] * 1e3) - step
        if k == N_STIMULI:
            return math.log10(self.radii[-2] * 1e3) + step
        return math.log10(self.radii[k - 1] * 1e3)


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

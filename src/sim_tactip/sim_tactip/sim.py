"""TacTipSim: a simulated TacTip over the stimulus plate (ROS-free).

Two paths compute the same model (docs/sim_tactip.md):
- the pose path (``set_pose`` / ``marker_positions`` / ``render`` / ``tap``)
  casts a PyBullet ray batch across the plate under the tip at every new pose
  and asks PyBullet for tip/stimulus closest points (contact);
- the fast path (``tap_batch``) casts the same rays once per stimulus, across
  its crest, and reuses that profile for every tap on it (the stimuli are
  prisms along y, so the profile is the whole geometry the tip can touch).
Both then conform the profile to the skin, sample the indentation over the
tip and map it to marker displacements with one matrix product.

Noise follows the paper's eq. (1): the tap pose gets robot-repeatability noise
(eps_y) and every camera frame gets marker noise (eps_x); labels are the
commanded pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .render import Renderer
from .scene import PyBulletScene, SceneConfig, SceneError
from .skin import SkinGeometry, SkinModel, conform

#: Spacing of the ray line across the plate (m).
PROFILE_STEP = 2e-5
#: Half-width of the per-stimulus profile (m) and the largest |position| it serves.
PROFILE_HALF = 0.045
MAX_POSITION_MM = 20.0
MAX_DEPTH_MM = 8.0
CHUNK = 256


@dataclass(frozen=True)
class NoiseModel:
    """Eq. (1) noise: eps_y on the tap pose (per tap), eps_x on markers (per frame)."""

    position_sigma: float = 1e-4  # m, x/y/z robot repeatability
    theta_sigma: float = math.radians(0.1)  # rad
    marker_sigma_px: float = 0.8  # px per coordinate per frame
    frames: int = 5  # frames averaged per tap (paper protocol)

    @classmethod
    def none(cls) -> NoiseModel:
        return cls(position_sigma=0.0, theta_sigma=0.0, marker_sigma_px=0.0)

    def __post_init__(self):
        if min(self.position_sigma, self.theta_sigma, self.marker_sigma_px) < 0:
            raise ValueError('noise sigmas must be >= 0')
        if self.frames < 1:
            raise ValueError('frames must be >= 1')


class TacTipSim:
    """The simulated sensor: pose in, marker positions, displacements and images out."""

    def __init__(
        self,
        seed: int = 0,
        scene=None,
        noise: NoiseModel = NoiseModel(),
        skin: SkinModel | None = None,
    ):
        self.config = SceneConfig.resolve(scene)
        c = self.config
        if skin is None:
            skin = SkinModel(
                tip_radius=c.tip_radius, marker_pitch=c.marker_pitch, marker_rings=c.marker_rings
            )
        self.noise = noise
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        self.world = PyBulletScene(c)
        self.skin = SkinGeometry(skin)
        self.renderer = Renderer(self.skin.marker_radius_px(), seed=self.seed)
        self._profiles: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._pose_cache = None
        self.last_contact = False
        pose = c.initial_pose
        self.set_pose(pose['x'], pose['y'], pose['z'], pose['theta'])

    @property
    def n_markers(self) -> int:
        return self.skin.model.n_markers

    def close(self) -> None:
        self.world.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self.close()

    # ---- pose path -------------------------------------------------------------------------

    def set_pose(self, x: float, y: float, z: float, theta: float) -> None:
        """Put the tip's apex at (x, y, z) with yaw theta (work frame, m, rad)."""
        pose = tuple(float(v) for v in (x, y, z, theta))
        if not all(math.isfinite(v) for v in pose):
            raise ValueError(f'pose must be finite, got {pose}')
        self.pose = pose

    def _clean_at_pose(self) -> tuple[np.ndarray, bool]:
        """Noise-free displacement (2M,) and contact flag at the current pose (cached)."""
        if self._pose_cache is not None and self._pose_cache[0] == self.pose:
            return self._pose_cache[1], self._pose_cache[2]
        x, y, z, theta = self.pose
        m = self.skin.model
        half = m.grid_half * math.sqrt(2) + m.conform_radius + 2 * PROFILE_STEP
        line = x + np.arange(-half, half + PROFILE_STEP / 2, PROFILE_STEP)
        surface = conform(self.world.surface_heights(line, y), PROFILE_STEP, m.conform_radius)
        under = self._sample(line, surface, np.array([x]), np.array([theta]))
        displacement = self.skin.displacement(self.skin.indentation(under, np.array([z])))[0]
        contact = self.world.tip_penetration((x, y, z + m.tip_radius)) > 0.0
        self._pose_cache = (self.pose, displacement.astype(np.float64), contact)
        return self._pose_cache[1], contact

    def contact(self) -> bool:
        """True when the undeformed tip interpenetrates a stimulus or the plate (PyBullet)."""
        return self._clean_at_pose()[1]

    def reference_positions(self) -> np.ndarray:
        """(M, 2) no-contact marker pixel positions, canonical order."""
        return self.skin.reference.copy()

    def marker_positions(self) -> np.ndarray:
        """(M, 2) marker pixel positions at the current pose with one frame's marker noise."""
        displacement, _ = self._clean_at_pose()
        noise = self.rng.normal(0.0, self.noise.marker_sigma_px, self.skin.reference.shape)
        return self.skin.reference + displacement.reshape(-1, 2) + noise

    def render(self, positions: np.ndarray | None = None) -> np.ndarray:
        """(480, 640) uint8 camera frame of markers at ``positions`` (default: current pose)."""
        if positions is None:
            positions = self.marker_positions()
        positions = np.asarray(positions, dtype=np.float64)
        if positions.shape != (self.n_markers, 2):
            raise ValueError(f'positions must be ({self.n_markers}, 2), got {positions.shape}')
        return self.renderer.render(positions)

    def _tap_pose(self, stimulus: int, position_mm, orientation_deg, depth_mm, y_mm=0.0):
        """Commanded tap poses with eps_y noise: apex x, y, z and yaw arrays."""
        stimulus = self.config.check_stimulus(stimulus)
        position_mm = np.atleast_1d(np.asarray(position_mm, dtype=np.float64))
        orientation_deg = np.broadcast_to(
            np.asarray(orientation_deg, dtype=np.float64), position_mm.shape
        )
        depth_mm = float(depth_mm)
        if not math.isfinite(depth_mm) or depth_mm < 0:
            raise ValueError(f'tap depth must be >= 0 mm, got {depth_mm}')
        if depth_mm > MAX_DEPTH_MM:
            raise ValueError(
                f'tap depth {depth_mm} mm exceeds the skin travel ({MAX_DEPTH_MM} mm)'
            )
        if not (np.all(np.isfinite(position_mm)) and np.all(np.isfinite(orientation_deg))):
            raise ValueError('tap positions and orientations must be finite')
        if np.any(np.abs(position_mm) > MAX_POSITION_MM):
            raise ValueError(f'tap position must be within +/-{MAX_POSITION_MM} mm of the crest')
        n = len(position_mm)
        eps = self.noise
        x = (
            self.config.crest_x(stimulus)
            + position_mm * 1e-3
            + self.rng.normal(0.0, eps.position_sigma, n)
        )
        y = float(y_mm) * 1e-3 + self.rng.normal(0.0, eps.position_sigma, n)
        z = self.config.surface_z - depth_mm * 1e-3 + self.rng.normal(0.0, eps.position_sigma, n)
        theta = np.radians(orientation_deg) + self.rng.normal(0.0, eps.theta_sigma, n)
        return stimulus, x, y, z, theta

    def tap(
        self,
        stimulus: int,
        position_mm: float,
        orientation_deg: float,
        depth_mm: float = 4.0,
        y_mm: float = 0.0,
    ) -> np.ndarray:
        """One tap by the paper's protocol on the pose path: (2M,) float32 displacement.

        The tip is brought to ``depth_mm`` below the crest at ``position_mm``
        across stimulus k (work frame) and yaw ``orientation_deg``; the marker
        positions of ``frames`` camera frames at the bottom are averaged and
        the reference subtracted. ``last_contact`` tells whether it touched.
        """
        _, x, y, z, theta = self._tap_pose(
            stimulus, [position_mm], [orientation_deg], depth_mm, y_mm
        )
        self.set_pose(x[0], y[0], z[0], theta[0])
        frames = [self.marker_positions() for _ in range(self.noise.frames)]
        self.last_contact = self.contact()
        return (np.mean(frames, axis=0) - self.skin.reference).ravel().astype(np.float32)

    # ---- fast path ---------------------------------------------------------------------------

    def _profile(self, stimulus: int):
        """Ray-cast (and conformed) surface line across stimulus k at y = 0, cached."""
        if stimulus not in self._profiles:
            line = self.config.crest_x(stimulus) + np.arange(
                -PROFILE_HALF, PROFILE_HALF + PROFILE_STEP / 2, PROFILE_STEP
            )
            raw = self.world.surface_heights(line, 0.0)
            raw = np.where(np.isfinite(raw), raw, self.config.plate_top_z - 1.0)
            self._profiles[stimulus] = (
                line,
                raw,
                conform(raw, PROFILE_STEP, self.skin.model.conform_radius),
            )
        return self._profiles[stimulus]

    def _sample(self, line, surface, x, theta) -> np.ndarray:
        """Surface height under every skin sample for tips at x with yaw theta: (N, G)."""
        a, b = self.skin.grid[:, 0], self.skin.grid[:, 1]
        world_x = x[:, None] + a * np.cos(theta)[:, None] - b * np.sin(theta)[:, None]
        return np.interp(world_x, line, surface)

    def tap_batch(self, stimulus: int, position_mm, orientation_deg, depth_mm: float = 4.0):
        """Many taps on stimulus k in marker space (no images).

        Returns (displacement (N, 2M) float32, contact (N,) bool). The marker
        noise of ``frames`` averaged frames is drawn as one normal of
        sigma / sqrt(frames), which has the same distribution.
        """
        stimulus, x, _, z, theta = self._tap_pose(stimulus, position_mm, orientation_deg, depth_mm)
        line, raw, surface = self._profile(stimulus)
        radius = self.skin.model.tip_radius
        out = np.empty((len(x), 2 * self.n_markers), np.float32)
        contact = np.empty(len(x), bool)
        window = np.arange(-radius, radius + PROFILE_STEP / 2, PROFILE_STEP)
        sphere = radius - np.sqrt(np.maximum(radius**2 - window**2, 0.0))
        for start in range(0, len(x), CHUNK):
            sl = slice(start, start + CHUNK)
            under = self._sample(line, surface, x[sl], theta[sl])
            out[sl] = self.skin.displacement(self.skin.indentation(under, z[sl]))
            gap = z[sl, None] + sphere - np.interp(x[sl, None] + window, line, raw)
            contact[sl] = gap.min(axis=1) < 0.0
        sigma = self.noise.marker_sigma_px / math.sqrt(self.noise.frames)
        out += self.rng.normal(0.0, sigma, out.shape).astype(np.float32)
        return out, contact


__all__ = ['TacTipSim', 'NoiseModel', 'SceneConfig', 'SceneError', 'SkinModel']

"""The stimulus plate: where each ridged stimulus lies, its radius and LROC label, and the
mapping between work-frame poses and (stimulus, position, orientation) labels. ROS-free and
PyBullet-free, so the rig's tools (recording converters, the tap CLI, the decision node) need
no simulator.

Nine ridged stimuli stand on the plate; stimulus k's crest runs along y at
x = (k - 5) * spacing, crest height ``surface_z`` (work frame, metres), and its block spans
crest_x +/- ``stimulus_half_width``. A label is (stimulus, position across the ridge in mm,
orientation in deg, LROC). A half turn of the sensor shows it the same ridge from the other
side, so (p, theta) and (-p, theta +/- 180 deg) name the same tap; labels are folded into
orientation [-90, 90) deg.

The plate is read from the ``scene`` section of the scene YAML installed with this package
(share/tactile_common/config/sim_scene.yaml, found through the ament index); the rig's plate is
laid out the same way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

N_STIMULI = 9
SCENE_FILE = 'config/sim_scene.yaml'


class PlateError(ValueError):
    """A plate file or value is invalid, or a label lies off its stimulus's block."""


def default_scene_path() -> Path:
    """The scene YAML installed with tactile_common (the source tree's copy when not installed)."""
    try:
        from ament_index_python.packages import (
            PackageNotFoundError,
            get_package_share_directory,
        )

        try:
            installed = Path(get_package_share_directory('tactile_common')) / SCENE_FILE
            if installed.exists():
                return installed
        except (PackageNotFoundError, OSError, ValueError):
            pass
    except ImportError:
        pass
    return Path(__file__).resolve().parents[1] / SCENE_FILE


def fold_labels(position_mm, orientation_deg):
    """(position mm, orientation deg in [-90, 90)) naming the same taps; numpy arrays or floats.

    Each half turn folded away negates the position.
    """
    position = np.asarray(position_mm, dtype=np.float64)
    orientation = np.asarray(orientation_deg, dtype=np.float64)
    half_turns = np.floor((orientation + 90.0) / 180.0)
    folded_position = np.where(half_turns % 2 == 1, -position, position)
    folded_orientation = orientation - 180.0 * half_turns
    if folded_position.ndim == 0 and folded_orientation.ndim == 0:
        return float(folded_position), float(folded_orientation)
    return folded_position, folded_orientation


@dataclass(frozen=True)
class TapLabel:
    """One tap's labels in the paper's units."""

    stimulus: int
    position_mm: float
    orientation_deg: float
    lroc: float


@dataclass(frozen=True)
class Plate:
    """Geometry of the stimulus plate, in metres and radians."""

    plate_top_z: float = 0.0
    surface_z: float = 0.010
    stimulus_spacing: float = 0.070
    stimulus_half_width: float = 0.030
    ridge_length: float = 0.200
    flank_angle: float = math.radians(60.0)
    radii: tuple = (0.00005, 0.00125, 0.0025, 0.005, 0.010, 0.020, 0.040, 0.080, 0.0)

    #: Sections of the scene YAML this class reads.
    SECTIONS = ('scene',)

    def __post_init__(self):
        object.__setattr__(self, 'radii', tuple(float(r) for r in self.radii))
        if len(self.radii) != N_STIMULI:
            raise PlateError(f'scene needs {N_STIMULI} radii, got {len(self.radii)}')
        if self.radii[-1] != 0.0 or any(not r > 0 for r in self.radii[:-1]):
            raise PlateError('radii 1..8 must be positive and stimulus 9 flat (0)')
        if not all(a < b for a, b in zip(self.radii[1:-2], self.radii[2:-1], strict=True)):
            raise PlateError('radii of stimuli 2..8 must increase')
        if not self.surface_z > self.plate_top_z:
            raise PlateError('surface_z must be above plate_top_z')
        if not 0 < self.flank_angle < math.pi / 2:
            raise PlateError('flank_angle must be in (0, 90) deg')
        if not 0 < 2 * self.stimulus_half_width <= self.stimulus_spacing:
            raise PlateError(
                'stimulus blocks must not overlap: need 0 < 2 * stimulus_half_width <= '
                f'stimulus_spacing, got {self.stimulus_half_width} and {self.stimulus_spacing}'
            )

    @classmethod
    def load(cls, path=None):
        """Read the plate (and, for subclasses, their other sections) from a scene YAML file."""
        path = Path(path) if path is not None else default_scene_path()
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except (OSError, yaml.YAMLError) as error:
            raise PlateError(f'cannot read scene file {path}: {error}') from error
        if not isinstance(data, dict):
            raise PlateError(f'{path}: a scene file is a mapping with a scene section')
        values = {}
        for section in cls.SECTIONS:
            values.update(data.get(section) or {})
        unknown = set(values) - set(cls.__dataclass_fields__)
        if unknown:
            raise PlateError(f'{path}: unknown scene keys {sorted(unknown)}')
        try:
            return cls(**values)
        except (TypeError, ValueError) as error:
            raise PlateError(f'{path}: {error}') from error

    @classmethod
    def resolve(cls, scene):
        """An instance from None (the default file), a path, a dict or an instance."""
        if scene is None:
            return cls.load()
        if isinstance(scene, cls):
            return scene
        if isinstance(scene, dict):
            return cls(**scene)
        return cls.load(scene)

    def check_stimulus(self, stimulus) -> int:
        """The stimulus number as an int; PlateError unless it is one of 1..9."""
        if (
            isinstance(stimulus, bool)
            or not isinstance(stimulus, int | float | np.integer | np.floating)
            or int(stimulus) != stimulus
            or not 1 <= stimulus <= N_STIMULI
        ):
            raise PlateError(f'unknown stimulus {stimulus!r}: stimuli are 1..{N_STIMULI}')
        return int(stimulus)

    def crest_x(self, stimulus) -> float:
        """Work-frame x of stimulus k's crest line (m)."""
        return (self.check_stimulus(stimulus) - 5) * self.stimulus_spacing

    def block(self, stimulus) -> tuple[float, float]:
        """Work-frame x range (m) of stimulus k's block."""
        crest = self.crest_x(stimulus)
        return crest - self.stimulus_half_width, crest + self.stimulus_half_width

    def lroc(self, stimulus) -> float:
        """LROC label: log10(radius / mm); 1 and 9 continue the equal spacing of 2..8."""
        k = self.check_stimulus(stimulus)
        step = math.log10(self.radii[2] / self.radii[1])
        if k == 1:
            return math.log10(self.radii[1] * 1e3) - step
        if k == N_STIMULI:
            return math.log10(self.radii[-2] * 1e3) + step
        return math.log10(self.radii[k - 1] * 1e3)

    @property
    def lrocs(self) -> tuple[float, ...]:
        """LROC labels of stimuli 1..9."""
        return tuple(self.lroc(k) for k in range(1, N_STIMULI + 1))

    def stimulus_for_lroc(self, lroc: float) -> int:
        """The stimulus whose LROC label is nearest ``lroc``."""
        if not math.isfinite(lroc):
            raise PlateError(f'LROC must be finite, got {lroc}')
        return int(np.argmin(np.abs(np.asarray(self.lrocs) - lroc))) + 1

    def stimulus_at(self, x: float, within_block: bool = False) -> int | None:
        """The stimulus whose crest is nearest work-frame x (m).

        With ``within_block``, None where x lies on no stimulus's block.
        """
        if not math.isfinite(x):
            raise PlateError(f'x must be finite, got {x}')
        stimulus = int(min(N_STIMULI, max(1, round(x / self.stimulus_spacing) + 5)))
        if within_block:
            low, high = self.block(stimulus)
            if not low <= x <= high:
                return None
        return stimulus

    def label(self, x: float, yaw: float, stimulus=None) -> TapLabel:
        """The folded labels of a tap at work-frame x (m) and sensor yaw (rad).

        ``stimulus``: the stimulus tapped; by default the one whose crest is nearest.
        """
        stimulus = self.stimulus_at(x) if stimulus is None else self.check_stimulus(stimulus)
        position_mm, orientation_deg = fold_labels(
            (x - self.crest_x(stimulus)) * 1e3, math.degrees(yaw)
        )
        return TapLabel(stimulus, position_mm, orientation_deg, self.lroc(stimulus))

    def tap_target(
        self, stimulus, position_mm: float, orientation_deg: float
    ) -> tuple[float, float]:
        """Work-frame (x m, yaw rad) of a tap at the given labels on stimulus k.

        PlateError where the position lies beyond the stimulus's block (that would touch a
        neighbour or the bare plate) or a value is not finite.
        """
        k = self.check_stimulus(stimulus)
        if not (math.isfinite(position_mm) and math.isfinite(orientation_deg)):
            raise PlateError(
                f'position and orientation must be finite, got {position_mm}, {orientation_deg}'
            )
        half_mm = self.stimulus_half_width * 1e3
        if abs(position_mm) > half_mm:
            raise PlateError(
                f'position {position_mm:g} mm lies beyond stimulus {k}\'s block '
                f'(+/-{half_mm:g} mm from its crest)'
            )
        return self.crest_x(k) + position_mm * 1e-3, math.radians(orientation_deg)


__all__ = [
    'N_STIMULI',
    'Plate',
    'PlateError',
    'TapLabel',
    'default_scene_path',
    'fold_labels',
]

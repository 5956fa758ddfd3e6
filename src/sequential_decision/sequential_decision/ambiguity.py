"""What a tap would tell, as the trained models see it (ROS-free): the active policy's map.

``AmbiguityMap`` holds, for taps binned by stimulus (curvature level, LROC) and
true position across the ridge (1 mm bins), a few of the models' own predictive
mixtures of labelled taps, each expressed relative to its tap's truth (position:
mixture over label minus true position, mm; orientation: minus true orientation,
deg, on the circle). So for a hypothesised truth (stimulus, position p,
orientation t) the map gives the likelihood the next tap would deliver:
``M(value - truth)``, with the models' real widths, multimodality (aliasing) and
biases where they have them. It is measured once by running the trained models
over a labelled data set (``ambiguity_map`` CLI), saved atomically as JSON, and
tabulated at load on fixed offset grids so that the active policy's
expected-entropy scoring is array look-ups (``log_likelihood``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np
from mdn_perception.mixture import Mixture
from tactile_common.atomic_file import write_atomically

from .fusion import loop_period, on_episode_circle
from .trust import TrustCalibration

FORMAT = 'tactile-ambiguity-map/2'
#: Quantities the map holds, with the step (paper units) and reach of its offset grid.
OFFSET_GRIDS = {'position': (0.5, 90.0), 'orientation': (1.0, None)}
#: Taps kept per (stimulus, position bin): the spread of the models' outputs there.
PER_BIN = 4


class AmbiguityMapError(Exception):
    """An ambiguity-map file is missing, corrupt or of another format."""


def offsets(quantity: str, period: float | None) -> np.ndarray:
    """The offset grid (value - truth) a quantity's likelihoods are tabulated on."""
    step, reach = OFFSET_GRIDS[quantity]
    if reach is None:  # the circle: [-period / 2, period / 2)
        return -period / 2 + step * np.arange(int(round(period / step)))
    n = int(round(reach / step))
    return step * np.arange(-n, n + 1)


@dataclass
class AmbiguityMap:
    lroc_levels: np.ndarray  # (C,) curvature of each stimulus in the data (LROC)
    position_edges: np.ndarray  # (P + 1,) mm
    #: quantity -> (weights, means, sigmas), each (C, P, R, K); means relative to the truth
    mixtures: dict
    #: How far a first tap can be trusted, from held-out taps (``trust``); None: not measured.
    trust: TrustCalibration | None = None
    #: quantity -> the label period of the models the map was made from (paper units).
    periods: dict = field(default_factory=lambda: {q: loop_period(q) for q in OFFSET_GRIDS})
    _tables: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        for name in self.mixtures:  # tabulated at load, not in the first decision
            self.log_likelihood(name)

    @classmethod
    def from_predictions(
        cls,
        position_mm,
        lroc,
        orientation_deg,
        mixtures: dict,
        position_bin_mm: float = 1.0,
        seed: int = 0,
    ) -> AmbiguityMap:
        """Keep ``PER_BIN`` labelled taps' mixtures per (curvature level, position bin).

        ``mixtures``: quantity -> Mixture with one row per tap. An empty bin borrows the
        nearest filled bin of the same curvature level.
        """
        position_mm = np.asarray(position_mm, dtype=float)
        truths = {'position': position_mm, 'orientation': np.asarray(orientation_deg, float)}
        levels, level_of = np.unique(
            np.round(np.asarray(lroc, dtype=float), 6), return_inverse=True
        )
        reach = np.ceil(np.abs(position_mm).max() / position_bin_mm) * position_bin_mm
        edges = np.arange(-reach, reach + position_bin_mm / 2, position_bin_mm)
        bin_of = np.clip(np.digitize(position_mm, edges) - 1, 0, len(edges) - 2)
        rng = np.random.default_rng(seed)
        chosen = np.zeros((len(levels), len(edges) - 1, PER_BIN), dtype=int)
        for c in range(len(levels)):
            filled = {}
            for b in range(len(edges) - 1):
                members = np.flatnonzero((level_of == c) & (bin_of == b))
                if len(members):
                    filled[b] = rng.choice(members, PER_BIN, replace=len(members) < PER_BIN)
            if not filled:
                raise ValueError(f'no tap at curvature {levels[c]}')
            known = np.array(sorted(filled))
            for b in range(len(edges) - 1):
                chosen[c, b] = filled[int(known[np.argmin(np.abs(known - b))])]
        table, periods = {}, {}
        for name, mixture in mixtures.items():
            if name not in OFFSET_GRIDS:
                continue
            period = periods[name] = loop_period(name, mixture.period)
            relative = mixture.means - truths[name][:, None]
            if period is not None:
                relative = (relative + period / 2) % period - period / 2
            table[name] = tuple(
                np.asarray(values)[chosen]
                for values in (mixture.weights, relative, mixture.sigmas)
            )
        if not table:
            raise ValueError(f'the map needs a model of one of {tuple(OFFSET_GRIDS)}')
        return cls(levels, edges, table, periods=periods)

    @classmethod
    def from_models(
        cls, models: dict, x, position_mm, lroc, orientation_deg, chunk: int = 4096
    ) -> AmbiguityMap:
        """Run each quantity's model (``predict(x) -> Mixture``) over labelled taps and keep
        a few per bin."""
        mixtures = {}
        for name, model in models.items():
            if name in OFFSET_GRIDS:
                mixtures[name] = on_episode_circle(
                    name,
                    Mixture.concatenate(
                        model.predict(x[i : i + chunk]) for i in range(0, len(x), chunk)
                    ),
                    model.label_period,
                )
        return cls.from_predictions(position_mm, lroc, orientation_deg, mixtures)

    @property
    def quantities(self) -> tuple:
        return tuple(self.mixtures)

    def position_bin(self, position_mm: np.ndarray) -> np.ndarray:
        """The bin of each true position; beyond the map, its edge bin."""
        index = np.digitize(position_mm, self.position_edges) - 1
        return np.clip(index, 0, len(self.position_edges) - 2)

    def level_mass(self, lroc_points: np.ndarray, probabilities: np.ndarray) -> np.ndarray:
        """Posterior mass of each curvature level (C,), each grid point to its nearest level."""
        nearest = np.argmin(np.abs(lroc_points[:, None] - self.lroc_levels), axis=1)
        mass = np.bincount(nearest, weights=probabilities, minlength=len(self.lroc_levels))
        return mass / mass.sum()

    def log_likelihood(self, quantity: str) -> np.ndarray:
        """log M(offset) of every kept tap on the quantity's offset grid: (C, P, R, O)."""
        if quantity not in self._tables:
            weights, means, sigmas = self.mixtures[quantity]
            shape = weights.shape[:3]
            k = weights.shape[-1]
            mixture = Mixture(
                weights.reshape(-1, k),
                means.reshape(-1, k),
                sigmas.reshape(-1, k),
                period=self.periods[quantity],
            )
            grid = offsets(quantity, self.periods[quantity])
            self._tables[quantity] = mixture.log_pdf(grid).reshape(*shape, len(grid))
        return self._tables[quantity]

    # -- file ------------------------------------------------------------------------------

    def to_json(self) -> dict:
        trust = {} if self.trust is None else {'trust': self.trust.to_json()}
        return {
            **trust,
            'format': FORMAT,
            'lroc_levels': self.lroc_levels.tolist(),
            'position_edges_mm': self.position_edges.tolist(),
            'periods': self.periods,
            'mixtures': {
                name: dict(
                    zip(('weights', 'means', 'sigmas'), (v.tolist() for v in values), strict=True)
                )
                for name, values in self.mixtures.items()
            },
        }

    def save(self, path) -> None:
        """Write atomically: a temp file in the same folder, fsync, rename."""
        write_atomically(path, json.dumps(self.to_json()))

    @classmethod
    def load(cls, path) -> AmbiguityMap:
        try:
            with open(path) as handle:
                data = json.load(handle)
        except FileNotFoundError as error:
            raise AmbiguityMapError(f'ambiguity map {path} does not exist') from error
        except (OSError, ValueError) as error:
            raise AmbiguityMapError(f'ambiguity map {path} is unreadable: {error}') from error
        if not isinstance(data, dict) or data.get('format') != FORMAT:
            raise AmbiguityMapError(
                f'{path} is not a {FORMAT} file (an older map: run ambiguity_map again)'
            )
        try:
            levels = np.asarray(data['lroc_levels'], dtype=float)
            edges = np.asarray(data['position_edges_mm'], dtype=float)
            mixtures = {
                name: tuple(
                    np.asarray(values[k], dtype=float) for k in ('weights', 'means', 'sigmas')
                )
                for name, values in data['mixtures'].items()
            }
            trust = TrustCalibration.from_json(data['trust']) if 'trust' in data else None
            # A map from before the periods were recorded: the defaults (orientation 180 deg).
            periods = {q: loop_period(q, data.get('periods', {}).get(q)) for q in mixtures}
        except (KeyError, TypeError, ValueError) as error:
            raise AmbiguityMapError(f'{path} is malformed: {error}') from error
        shape = (len(levels), len(edges) - 1)
        for name, values in mixtures.items():
            if name not in OFFSET_GRIDS:
                raise AmbiguityMapError(f'{path}: unknown quantity {name!r}')
            if len({v.shape for v in values}) != 1 or values[0].shape[:2] != shape:
                raise AmbiguityMapError(f'{path}: {name} tables are not {shape} x taps x K')
            weights, means, sigmas = values
            if not (np.all(np.isfinite(means)) and np.all(weights >= 0) and np.all(sigmas > 0)):
                raise AmbiguityMapError(f'{path}: {name} holds invalid mixtures')
        if not mixtures:
            raise AmbiguityMapError(f'{path}: no quantity in the map')
        return cls(levels, edges, mixtures, trust, periods)

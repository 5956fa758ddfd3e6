"""Where taps are ambiguous, as a trained model sees it (ROS-free).

``AmbiguityMap`` holds the mean entropy (nats, paper units) a model predicts
for taps binned by their true position across the ridge (mm) and curvature
(LROC): high near the sharp ridges' free space and everywhere on the flat
stimulus, low across a ridge's crest. It is measured by running the trained
models over a labelled data set, so it is what the model learnt about
aliasing. The active policy uses it to score candidate re-tap moves against
its current posterior; positions outside the map (beyond the training
range) cost the map's worst bin.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
from tactile_common.atomic_file import write_atomically

FORMAT = 'tactile-ambiguity-map/1'


class AmbiguityMapError(Exception):
    """An ambiguity-map file is missing, corrupt or of another format."""


@dataclass
class AmbiguityMap:
    position_edges: np.ndarray  # (P + 1,) mm
    lroc_edges: np.ndarray  # (C + 1,)
    mean_entropy: dict  # quantity -> (P, C) nats

    @classmethod
    def from_predictions(
        cls, position_mm, lroc, entropies: dict, position_bin_mm: float = 1.0
    ) -> AmbiguityMap:
        """Bin the predicted entropies of labelled taps by true position and curvature."""
        position_mm = np.asarray(position_mm, dtype=float)
        lroc = np.asarray(lroc, dtype=float)
        reach = np.ceil(np.abs(position_mm).max() / position_bin_mm) * position_bin_mm
        position_edges = np.arange(-reach, reach + position_bin_mm / 2, position_bin_mm)
        levels = np.unique(np.round(lroc, 6))
        if len(levels) > 1:
            middles = (levels[1:] + levels[:-1]) / 2
            gap = np.min(np.diff(levels))
            lroc_edges = np.concatenate([[levels[0] - gap / 2], middles, [levels[-1] + gap / 2]])
        else:
            lroc_edges = np.array([levels[0] - 0.5, levels[0] + 0.5])
        p_index = np.clip(np.digitize(position_mm, position_edges) - 1, 0, len(position_edges) - 2)
        c_index = np.clip(np.digitize(lroc, lroc_edges) - 1, 0, len(lroc_edges) - 2)
        shape = (len(position_edges) - 1, len(lroc_edges) - 1)
        counts = np.zeros(shape)
        np.add.at(counts, (p_index, c_index), 1.0)
        mean_entropy = {}
        for name, values in entropies.items():
            sums = np.zeros(shape)
            np.add.at(sums, (p_index, c_index), np.asarray(values, dtype=float))
            table = np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)
            # Empty bins take the worst value seen: nothing is known about them.
            mean_entropy[name] = np.where(np.isnan(table), np.nanmax(table), table)
        return cls(position_edges, lroc_edges, mean_entropy)

    @classmethod
    def from_models(cls, models: dict, x, position_mm, lroc, chunk: int = 4096) -> AmbiguityMap:
        """Run each quantity's model (``predict(x) -> Mixture``) over labelled taps and bin."""
        entropies = {}
        for name, model in models.items():
            entropies[name] = np.concatenate(
                [model.predict(x[i : i + chunk]).entropy() for i in range(0, len(x), chunk)]
            )
        return cls.from_predictions(position_mm, lroc, entropies)

    def expected_entropy(
        self, quantity: str, label_probabilities: np.ndarray, labels_mm: np.ndarray, lroc_mass
    ) -> float:
        """Mean predicted entropy of a tap whose true position has the given distribution.

        ``label_probabilities`` (G,) over ``labels_mm`` (G,), the posterior of the
        position the next tap will have; ``lroc_mass`` (C,) the posterior mass of
        each curvature bin. Labels off the map cost its worst bin.
        """
        table = self.mean_entropy[quantity]
        index = np.digitize(labels_mm, self.position_edges) - 1
        inside = (index >= 0) & (index < table.shape[0])
        per_bin = np.bincount(
            index[inside], weights=label_probabilities[inside], minlength=table.shape[0]
        )
        outside = float(label_probabilities[~inside].sum())
        return float(per_bin @ table @ lroc_mass + outside * table.max())

    def lroc_mass(self, lroc_points: np.ndarray, probabilities: np.ndarray) -> np.ndarray:
        """Posterior mass of each curvature bin (C,), from a curvature posterior on a grid."""
        index = np.clip(np.digitize(lroc_points, self.lroc_edges) - 1, 0, len(self.lroc_edges) - 2)
        mass = np.bincount(index, weights=probabilities, minlength=len(self.lroc_edges) - 1)
        return mass / mass.sum()

    def uniform_lroc_mass(self) -> np.ndarray:
        n = len(self.lroc_edges) - 1
        return np.full(n, 1.0 / n)

    # -- file ------------------------------------------------------------------------------

    def to_json(self) -> dict:
        return {
            'format': FORMAT,
            'position_edges_mm': self.position_edges.tolist(),
            'lroc_edges': self.lroc_edges.tolist(),
            'mean_entropy_nats': {k: v.tolist() for k, v in self.mean_entropy.items()},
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
            raise AmbiguityMapError(f'{path} is not a {FORMAT} file')
        try:
            result = cls(
                np.asarray(data['position_edges_mm'], dtype=float),
                np.asarray(data['lroc_edges'], dtype=float),
                {k: np.asarray(v, dtype=float) for k, v in data['mean_entropy_nats'].items()},
            )
        except (KeyError, TypeError, ValueError) as error:
            raise AmbiguityMapError(f'{path} is malformed: {error}') from error
        shape = (len(result.position_edges) - 1, len(result.lroc_edges) - 1)
        for name, table in result.mean_entropy.items():
            if table.shape != shape or not np.all(np.isfinite(table)):
                raise AmbiguityMapError(f'{path}: table {name} is not a finite {shape} array')
        return result

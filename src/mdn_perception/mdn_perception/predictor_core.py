"""The predictor's ROS-free core: load one model per quantity, check a tap, predict in SI.

Models come from files or directories (every ``*.pt`` in a directory); each
quantity may appear once and all models must take the same input length. A tap
is refused with a reason code ('wrong_length', 'not_finite') before any model
sees it. Estimates are converted from the paper's units to the messages' SI
units (position m, orientation rad, curvature LROC), entropy included: the
entropy of the density in SI units is the one in paper units plus log(scale).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from .data import QUANTITIES
from .mixture import Mixture
from .model_file import ModelFileError, load_model
from .trained import TrainedModel

#: The order estimates are published in.
QUANTITY_ORDER = tuple(QUANTITIES)


class InputRejected(ValueError):
    """A tap the models cannot take; ``reason`` is the short code counted on ~/status."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


@dataclass
class Estimate:
    """One quantity's prediction for one tap, in SI units (the QuantityEstimate fields)."""

    name: str
    unit: str
    mode: float
    mean: float
    std: float
    entropy: float
    weights: np.ndarray
    means: np.ndarray
    sigmas: np.ndarray


def model_paths(spec) -> list[str]:
    """Files named by ``spec`` (a path, comma-separated paths or a list); a dir gives its *.pt."""
    if isinstance(spec, str):
        spec = [part.strip() for part in spec.split(',') if part.strip()]
    paths = []
    for entry in spec:
        if os.path.isdir(entry):
            found = sorted(
                os.path.join(entry, name) for name in os.listdir(entry) if name.endswith('.pt')
            )
            if not found:
                raise ModelFileError(f'model directory {entry} holds no *.pt model file')
            paths += found
        else:
            paths.append(entry)
    if not paths:
        raise ModelFileError('no model files given')
    return paths


def to_si(mixture: Mixture, quantity_name: str) -> list[Estimate]:
    """Per-row Estimates of ``mixture`` (paper units) in the quantity's SI unit."""
    spec = QUANTITIES[quantity_name]
    si = mixture.scaled(spec.si_scale)
    mode, mean, std, entropy = si.mode(), si.mean(), si.std(), si.entropy()
    return [
        Estimate(
            spec.name,
            spec.si_unit,
            float(mode[row]),
            float(mean[row]),
            float(std[row]),
            float(entropy[row]),
            si.weights[row],
            si.means[row],
            si.sigmas[row],
        )
        for row in range(len(si))
    ]


class PredictorCore:
    """Models of one or more quantities behind one input check."""

    def __init__(self, models: list[TrainedModel]):
        if not models:
            raise ModelFileError('no models loaded')
        by_quantity: dict[str, TrainedModel] = {}
        for model in models:
            if model.quantity in by_quantity:
                raise ModelFileError(
                    f'two models of {model.quantity}: {by_quantity[model.quantity].model_id} '
                    f'and {model.model_id}; give one per quantity'
                )
            by_quantity[model.quantity] = model
        lengths = {model.input_length for model in models}
        if len(lengths) != 1:
            raise ModelFileError(
                'models are mismatched: they take different input lengths '
                + ', '.join(f'{m.quantity}={m.input_length}' for m in models)
            )
        self.input_length = lengths.pop()
        self.models = {q: by_quantity[q] for q in QUANTITY_ORDER if q in by_quantity}
        self.model_id = ','.join(model.model_id or model.kind for model in self.models.values())

    @classmethod
    def from_paths(cls, spec, input_length: int | None = None) -> PredictorCore:
        """Load every model ``spec`` names (ModelFileError with the reason otherwise)."""
        return cls([load_model(path, input_length=input_length) for path in model_paths(spec)])

    def check(self, x) -> np.ndarray:
        """``x`` as a float32 (N, input_length) array, or InputRejected with the reason."""
        x = np.asarray(x, dtype=np.float32)
        if x.ndim == 1:
            x = x[None, :]
        if x.ndim != 2 or x.shape[1] != self.input_length:
            raise InputRejected(
                'wrong_length',
                f'displacement has {x.shape[-1] if x.ndim else 0} values, '
                f'the models take {self.input_length}',
            )
        if not np.all(np.isfinite(x)):
            raise InputRejected('not_finite', 'displacement contains NaN or inf')
        return x

    def predict(self, x) -> dict[str, Mixture]:
        """The mixture of every quantity for each row of ``x``, in the paper's units."""
        x = self.check(x)
        return {name: model.predict(x) for name, model in self.models.items()}

    def estimates(self, x) -> list[list[Estimate]]:
        """Per row of ``x``, one SI Estimate per quantity (in QUANTITY_ORDER)."""
        mixtures = self.predict(x)
        per_quantity = [to_si(mixture, name) for name, mixture in mixtures.items()]
        return [list(row) for row in zip(*per_quantity, strict=True)]

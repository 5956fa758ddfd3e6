"""A trained model of one quantity, whatever its kind, and the registry of kinds.

ROS-free. Every kind ('mdn', 'nn', 'gp', ...) is a ``TrainedModel`` subclass
that predicts a ``Mixture`` in the paper's units from raw displacements in
pixels, and can turn itself into a ``state()`` of tensors and plain values (what
``model_file`` saves) and back with ``from_state``. A kind registers itself
with ``register_kind``; ``kind_class`` finds it, importing the module of a
built-in kind on first use so that loading a file needs no extra import.
"""

from __future__ import annotations

import importlib

import numpy as np

from .data import quantity as lookup_quantity
from .mixture import Mixture

_KINDS: dict[str, type[TrainedModel]] = {}
#: Modules that define the kinds shipped with this package (imported on first use).
BUILTIN_KIND_MODULES = {
    'mdn': 'mdn_perception.neural',
    'nn': 'mdn_perception.neural',
}


class TrainedModel:
    """Base of every kind: metadata, input validation and the predict contract."""

    kind = ''
    #: Which file this model came from (name@hash), set by model_file.load_model.
    model_id = ''

    def __init__(self, quantity: str, input_length: int, config: dict):
        spec = lookup_quantity(quantity)
        self.quantity = spec.name
        self.unit = spec.unit
        self.input_length = int(input_length)
        self.config = dict(config)

    @property
    def period(self) -> float | None:
        """The period of this model's output (None: a linear target)."""
        return None

    def check_input(self, x) -> np.ndarray:
        """``x`` as a float32 (N, input_length) array; ValueError with the reason otherwise."""
        x = np.asarray(x, dtype=np.float32)
        if x.ndim == 1:
            x = x[None, :]
        if x.ndim != 2 or x.shape[1] != self.input_length:
            raise ValueError(
                f'{self.kind} model of {self.quantity} takes (N, {self.input_length}) '
                f'displacements, got shape {tuple(x.shape)}'
            )
        if not np.all(np.isfinite(x)):
            raise ValueError('displacements contain NaN or inf')
        return x

    def predict(self, x) -> Mixture:
        """The predicted mixture for each row of ``x`` (N, input_length) pixels, paper units."""
        raise NotImplementedError

    def metadata(self) -> dict:
        """The plain values every state carries."""
        return {
            'quantity': self.quantity,
            'input_length': self.input_length,
            'config': self.config,
        }

    def state(self) -> dict:
        """Tensors and plain values from which ``from_state`` rebuilds this model."""
        raise NotImplementedError

    @classmethod
    def from_state(cls, state: dict) -> TrainedModel:
        raise NotImplementedError

    def __repr__(self) -> str:
        return f'{type(self).__name__}({self.quantity} [{self.unit}], {self.input_length} inputs)'


def register_kind(kind: str, cls: type[TrainedModel]) -> None:
    """Make ``kind`` loadable: ``cls`` provides ``state()`` and ``from_state(state)``."""
    if not (isinstance(cls, type) and issubclass(cls, TrainedModel)):
        raise TypeError(f'{cls!r} is not a TrainedModel subclass')
    existing = _KINDS.get(kind)
    if existing is not None and existing is not cls:
        raise ValueError(f'kind {kind!r} is already registered to {existing.__name__}')
    cls.kind = kind
    _KINDS[kind] = cls


def kind_class(kind: str) -> type[TrainedModel]:
    """The class registered for ``kind``; KeyError naming the known kinds otherwise."""
    if kind not in _KINDS and kind in BUILTIN_KIND_MODULES:
        importlib.import_module(BUILTIN_KIND_MODULES[kind])
    try:
        return _KINDS[kind]
    except KeyError:
        known = sorted(set(_KINDS) | set(BUILTIN_KIND_MODULES))
        raise KeyError(f'unknown model kind {kind!r}; known kinds: {", ".join(known)}') from None

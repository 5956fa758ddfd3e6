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

#: Any |displacement| above this (pixels) is refused whatever the model: no real marker moves
#: that far in one tap (the camera image is 640 x 480). The bound old model files, which carry
#: no training spread, are held to.
MAX_DISPLACEMENT_PX = 1000.0
#: Each input may lie this fraction of its training span beyond the span on either side...
SPREAD_MARGIN_FRACTION = 0.5
#: ...plus this many pixels (so inputs that barely moved in training keep some room).
SPREAD_MARGIN_PX = 2.0
#: A published mode or mean further than this many training-target stds from the targets'
#: mean is refused as 'absurd_output' (models that know their target spread).
ABSURD_OUTPUT_SCALES = 50.0

_KINDS: dict[str, type[TrainedModel]] = {}
#: Modules that define the kinds shipped with this package (imported on first use).
BUILTIN_KIND_MODULES = {
    'mdn': 'mdn_perception.neural',
    'nn': 'mdn_perception.neural',
    'gp': 'mdn_perception.gp',
}


class InputRejected(ValueError):
    """Inputs a model cannot take (or outputs it must not give); ``reason`` is a short code:
    'wrong_length', 'not_finite', 'out_of_range', 'non_finite_output', 'absurd_output'."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


def check_displacements(x, input_length: int) -> np.ndarray:
    """``x`` ((L,) or (N, L) pixels) as float32 (N, L), or InputRejected saying why not."""
    x = np.asarray(x, dtype=np.float32)
    if x.ndim == 1:
        x = x[None, :]
    if x.ndim != 2 or x.shape[1] != input_length:
        raise InputRejected(
            'wrong_length',
            f'displacement has {x.shape[-1] if x.ndim else 0} values per tap, '
            f'the models take {input_length}',
        )
    if not np.all(np.isfinite(x)):
        raise InputRejected('not_finite', 'displacement contains NaN or inf')
    return x


class InputSpread:
    """Per-input minimum and maximum of the training displacements (pixels).

    A tap is accepted where every value lies within them widened on each side by
    SPREAD_MARGIN_FRACTION of the span plus SPREAD_MARGIN_PX, and within
    +/- MAX_DISPLACEMENT_PX (``accepted``).
    """

    def __init__(self, low, high):
        self.low = np.asarray(low, dtype=np.float64).reshape(-1)
        self.high = np.asarray(high, dtype=np.float64).reshape(-1)
        if self.low.shape != self.high.shape or not np.all(self.low <= self.high):
            raise ValueError('input spread: low and high must be equal-length with low <= high')

    @classmethod
    def of(cls, x) -> InputSpread:
        """The spread of training inputs ``x`` (N, L)."""
        x = np.asarray(x, dtype=np.float64)
        return cls(x.min(axis=0), x.max(axis=0))

    def accepted(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) float32 bounds a tap's values must lie within."""
        margin = SPREAD_MARGIN_FRACTION * (self.high - self.low) + SPREAD_MARGIN_PX
        bound = MAX_DISPLACEMENT_PX
        return (
            np.clip(self.low - margin, -bound, bound).astype(np.float32),
            np.clip(self.high + margin, -bound, bound).astype(np.float32),
        )

    def state(self) -> dict:
        return {'low': self.low.tolist(), 'high': self.high.tolist()}

    @classmethod
    def from_state(cls, state: dict) -> InputSpread:
        return cls(state['low'], state['high'])


def check_range(x: np.ndarray, low: np.ndarray, high: np.ndarray) -> None:
    """InputRejected('out_of_range') unless every value of ``x`` (N, L) is in [low, high]."""
    if np.all(x >= low) and np.all(x <= high):
        return
    outside = (x < low) | (x > high)
    row, column = np.unravel_index(np.argmax(outside), x.shape)
    raise InputRejected(
        'out_of_range',
        f'{int(outside.sum())} displacement value(s) outside the range the models were trained '
        f'on, e.g. value {column}: {float(x[row, column]):.4g} px, accepted '
        f'[{low[column]:.4g}, {high[column]:.4g}] px',
    )


class TrainedModel:
    """Base of every kind: metadata, input validation and the predict contract."""

    kind = ''
    #: Which file this model came from (name@hash), set by model_file.load_model.
    model_id = ''
    #: The training inputs' InputSpread (set by training, saved in the model file); None for a
    #: model that does not know it (a file written before it was stored).
    input_spread: InputSpread | None = None
    #: How ``train``'s built-in search chose its settings (``training.search_defaults``'s
    #: result: what it tried, what it chose), saved in the model file; None when the settings
    #: were given (``--config``, flags) or the file predates it.
    hyperparameter_search: dict | None = None

    def __init__(self, quantity: str, input_length: int, config: dict):
        spec = lookup_quantity(quantity)
        self.quantity = spec.name
        self.unit = spec.unit
        self.input_length = int(input_length)
        self.config = dict(config)
        #: The period of the quantity's label in the paper's unit (None: linear): the training
        #: set's declaration, saved in the model file's header ('period'); a model whose file
        #: predates it, or that was never told, has the quantity's default (orientation 180
        #: deg). Whatever the model's own output does (``period``), the loop and ``evaluate``
        #: compare its answers modulo this one.
        self.label_period: float | None = spec.period

    @property
    def period(self) -> float | None:
        """The period of this model's output mixture (None: a linear target, as the paper's
        linear orientation models; a wrap-aware model's is its ``label_period``)."""
        return None

    def check_input(self, x) -> np.ndarray:
        """``x`` as a float32 (N, input_length) array; InputRejected with the reason otherwise."""
        return check_displacements(x, self.input_length)

    def predict(self, x) -> Mixture:
        """The predicted mixture for each row of ``x`` (N, input_length) pixels, paper units."""
        raise NotImplementedError

    def mixture_arrays(self, x) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(weights, means, sigmas) (N, K) of ``predict(x)``; kinds may skip the Mixture."""
        mixture = self.predict(x)
        return mixture.weights, mixture.means, mixture.sigmas

    def accepted_inputs(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) bounds of each input: ``input_spread``'s with its margin, or, where it
        is unknown, +/- MAX_DISPLACEMENT_PX."""
        if self.input_spread is None:
            bound = np.full(self.input_length, MAX_DISPLACEMENT_PX, dtype=np.float32)
            return -bound, bound
        return self.input_spread.accepted()

    def target_spread(self) -> tuple[float, float] | None:
        """(centre, scale) of the training targets in paper units, for a linear target whose
        model knows them; point estimates beyond ABSURD_OUTPUT_SCALES scales are refused."""
        return None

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

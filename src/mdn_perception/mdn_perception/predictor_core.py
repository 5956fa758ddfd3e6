"""The predictor's ROS-free core: load one model per quantity, check a tap, predict in SI.

Models come from files or directories (every ``*.pt`` in a directory); each
quantity may appear once and all models must take the same input length. A tap
is refused with a reason code before any model sees it: 'wrong_length',
'not_finite', 'out_of_range' (a value outside the training inputs' range with
its margin, or beyond +/- MAX_DISPLACEMENT_PX for a model that does not know
that range); and after, when an answer would hold a non-finite value
('non_finite_output') or a point estimate far outside the training targets
('absurd_output'). Estimates are converted from the paper's units to the
messages' SI units (position m, orientation rad, curvature LROC), entropy
included: the entropy of the density in SI units is the one in paper units plus
log(scale).

One tap (the node's case) of linear MDNs sharing K goes through ``TapKernel``: the
whole answer in preallocated buffers, about 70 numpy calls, what a tap arriving to cold
caches costs least. Otherwise, for a few taps, the neural models run as one stacked pass
(``StackedForward``) and the quantities that share a period are summarised as one
``Mixture`` of several rows; ``predict`` and ``to_si`` are the per-model path both
equal. ``TapHandler`` is what the node runs per message: it never raises, counts every
refusal by reason (and 'internal_error' for any exception), and notes gaps in the tap ids.
``ModelSource`` loads the models a path names and reloads them when its files change.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
from tactile_common.callback_guard import ErrorsOncePerKind
from tactile_common.health import HealthCounters

from .data import QUANTITIES
from .mixture import Mixture
from .model_file import ModelFileError, load_model
from .neural import SMALL_BATCH, NeuralModel, StackedForward
from .tap_kernel import TapKernel, takes
from .trained import (
    ABSURD_OUTPUT_SCALES,
    InputRejected,
    TrainedModel,
    check_displacements,
    check_range,
)

__all__ = [
    'Estimate',
    'InputRejected',
    'ModelSource',
    'NoModelYet',
    'PredictorCore',
    'TapHandler',
    'TapSequence',
    'model_paths',
    'to_si',
]

#: The order estimates are published in.
QUANTITY_ORDER = tuple(QUANTITIES)
#: How to make models, for a predictor that has none yet.
MAKE_MODELS = (
    'tactile_ws/demo.sh trains models/ (or: ros2 run mdn_perception train --data DATA.h5 '
    '--quantity position --out models/position.pt, and orientation, curvature), or '
    'ros2 param set /predictor models PATH names trained ones'
)


class NoModelYet(ModelFileError):
    """The path names no model file yet (missing, or a directory without *.pt)."""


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
    """Files named by ``spec`` (a path, comma-separated paths or a list); a dir gives its *.pt.

    NoModelYet when a path does not exist or a directory holds no *.pt.
    """
    if isinstance(spec, str):
        spec = [part.strip() for part in spec.split(',') if part.strip()]
    paths = []
    for entry in spec:
        if os.path.isdir(entry):
            found = sorted(
                os.path.join(entry, name) for name in os.listdir(entry) if name.endswith('.pt')
            )
            if not found:
                raise NoModelYet(f'model directory {entry} holds no *.pt model file')
            paths += found
        elif not os.path.exists(entry):
            raise NoModelYet(f'model file {entry} is missing')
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
        # A tap must suit every model: the narrowest of their accepted ranges.
        bounds = [model.accepted_inputs() for model in self.models.values()]
        self.accept_low = np.max([low for low, _ in bounds], axis=0)
        self.accept_high = np.min([high for _, high in bounds], axis=0)
        self.spread_known = all(m.input_spread is not None for m in self.models.values())
        neural = [m for m in self.models.values() if isinstance(m, NeuralModel)]
        self._stacked = StackedForward(neural) if neural else None
        self._layout = self._summary_layout()
        kernel_models = list(self.models.values())
        self._kernel = TapKernel(kernel_models) if takes(kernel_models) else None
        self._units = [QUANTITIES[name].si_unit for name in self.models]

    def _summary_layout(self) -> list[_Group]:
        """The quantities summarised together: one group per period in SI units."""
        groups: dict[float | None, list[str]] = {}
        for name, model in self.models.items():
            factor = QUANTITIES[name].si_scale
            period = None if model.period is None else model.period * factor
            groups.setdefault(period, []).append(name)
        return [
            _Group(period, [self.models[n] for n in names]) for period, names in groups.items()
        ]

    @classmethod
    def from_paths(cls, spec, input_length: int | None = None) -> PredictorCore:
        """Load every model ``spec`` names (ModelFileError with the reason otherwise)."""
        return cls([load_model(path, input_length=input_length) for path in model_paths(spec)])

    def check(self, x) -> np.ndarray:
        """``x`` as a float32 (N, input_length) array, or InputRejected with the reason."""
        x = np.asarray(x, dtype=np.float32)
        if x.ndim == 1:
            x = x[None, :]
        # One comparison accepts a good tap (NaN fails it too); the full checks say why not.
        if x.ndim == 2 and x.shape[1] == self.input_length:
            if ((x >= self.accept_low) & (x <= self.accept_high)).all():
                return x
        x = check_displacements(x, self.input_length)
        check_range(x, self.accept_low, self.accept_high)
        return x

    def predict(self, x) -> dict[str, Mixture]:
        """The mixture of every quantity for each row of ``x``, in the paper's units."""
        x = self.check(x)
        return {name: model.predict(x) for name, model in self.models.items()}

    def components(self, x: np.ndarray) -> dict[str, tuple[np.ndarray, ...]]:
        """(weights, means, sigmas) (N, K) of every quantity in paper units, checked ``x``."""
        stacked = self._stacked is not None and len(x) <= SMALL_BATCH
        outputs = iter(self._stacked(x) if stacked else ())
        found = {}
        for name, model in self.models.items():
            if stacked and isinstance(model, NeuralModel):
                found[name] = next(outputs)
                continue
            try:
                found[name] = model.mixture_arrays(x)
            except ValueError as error:  # a kind's Mixture refuses non-finite outputs
                raise InputRejected('non_finite_output', f'{name}: {error}') from None
        return found

    def estimates(self, x) -> list[list[Estimate]]:
        """Per row of ``x``, one SI Estimate per quantity (in QUANTITY_ORDER).

        InputRejected for a refused input, or for an answer that would hold a non-finite
        value ('non_finite_output') or a mode or mean beyond ABSURD_OUTPUT_SCALES training
        stds ('absurd_output').
        """
        x = self.check(x)
        if len(x) == 1 and self._kernel is not None:
            found = self._kernel_estimates(x[0])
            if found is not None:
                return [found]
        n = len(x)
        components = self.components(x)
        found = {}
        for group in self._layout:
            found.update(group.estimates(components, n))
        return [[found[name][row] for name in self.models] for row in range(n)]

    def _kernel_estimates(self, x: np.ndarray) -> list[Estimate] | None:
        """One checked tap's Estimates through the kernel; None when its answer would be
        refused (the general path then says why)."""
        kernel = self._kernel
        block = kernel(x)
        if block is None or not kernel.sound():
            return None
        block = block.copy()
        k = kernel.k
        rows = block[:, 3 * k :].tolist()
        return [
            Estimate(
                name, unit, *rows[i], block[i, :k], block[i, k : 2 * k], block[i, 2 * k : 3 * k]
            )
            for i, (name, unit) in enumerate(zip(kernel.names, self._units, strict=True))
        ]


class _Group:
    """Quantities of one period (SI units), summarised as the rows of one Mixture."""

    def __init__(self, period: float | None, models: list[TrainedModel]):
        self.period = period
        self.names = [model.quantity for model in models]
        self.units = [QUANTITIES[name].si_unit for name in self.names]
        self.factors = np.array([QUANTITIES[name].si_scale for name in self.names])[:, None]
        targets = [model.target_spread() for model in models]
        # Point estimates beyond these many SI units from these centres are absurd.
        self.centres = np.array([0.0 if t is None else t[0] for t in targets]) * self.factors[:, 0]
        self.limits = (
            np.array([np.inf if t is None else ABSURD_OUTPUT_SCALES * t[1] for t in targets])
            * self.factors[:, 0]
        )
        self.label = '/'.join(self.names)

    def estimates(self, components, n: int) -> dict[str, list[Estimate]]:
        """Per quantity, the SI Estimates of its ``n`` rows; quantities with fewer components
        than the group's most are padded with weight-0 copies of their last."""
        parts = [components[name] for name in self.names]
        widths = [w.shape[1] for w, _, _ in parts]
        k = max(widths)
        if min(widths) < k:
            parts = [_padded(part, k) for part in parts]
        factors = np.repeat(self.factors, n, axis=0) if n > 1 else self.factors
        weights, means, sigmas = (np.concatenate(arrays) for arrays in zip(*parts, strict=True))
        try:
            mixture = Mixture(weights, means * factors, sigmas * factors, period=self.period)
        except ValueError as error:
            raise InputRejected('non_finite_output', f'{self.label}: {error}') from None
        summary = np.array([mixture.mode(), mixture.mean(), mixture.std(), mixture.entropy()])
        if not np.isfinite(summary).all():
            raise InputRejected('non_finite_output', f'{self.label}: a summary is not finite')
        far = np.abs(summary[:2].reshape(2, len(self.names), n) - self.centres[:, None])
        if (far.max(axis=(0, 2)) > self.limits).any():
            index = int(np.argmax(far.max(axis=(0, 2)) / self.limits))
            raise InputRejected(
                'absurd_output',
                f'{self.names[index]}: estimate more than {ABSURD_OUTPUT_SCALES:g} training '
                'stds from the training mean',
            )
        rows = summary.T.tolist()
        found = {}
        for index, (name, unit, width) in enumerate(
            zip(self.names, self.units, widths, strict=True)
        ):
            found[name] = [
                Estimate(
                    name,
                    unit,
                    *rows[row],
                    mixture.weights[row, :width],
                    mixture.means[row, :width],
                    mixture.sigmas[row, :width],
                )
                for row in range(index * n, (index + 1) * n)
            ]
        return found


def _padded(part, k: int) -> tuple[np.ndarray, ...]:
    """(weights, means, sigmas) widened to ``k`` components by weight-0 copies of the last."""
    weights, means, sigmas = part
    extra = k - weights.shape[1]
    if not extra:
        return part
    return (
        np.concatenate([weights, np.zeros((len(weights), extra))], axis=1),
        np.concatenate([means, np.repeat(means[:, -1:], extra, axis=1)], axis=1),
        np.concatenate([sigmas, np.repeat(sigmas[:, -1:], extra, axis=1)], axis=1),
    )


class ModelSource:
    """The models a ``spec`` names, loaded again whenever its files change."""

    def __init__(self, spec):
        self.spec = spec
        self.error = ''
        self._signature = None

    def load(self) -> PredictorCore | None:
        """A core of the current files if they changed since the last call, else None.

        ModelFileError (NoModelYet when there is no model file) says why they do not load;
        the same files are not tried twice.
        """
        try:
            paths = model_paths(self.spec)
            signature = [
                (path, os.stat(path).st_mtime_ns, os.stat(path).st_size) for path in paths
            ]
        except OSError as error:
            self.error = f'model file {error.filename} is missing'
            raise NoModelYet(self.error) from None
        except ModelFileError as error:
            self.error = str(error)
            raise
        if signature == self._signature:
            if self.error:
                raise ModelFileError(self.error)
            return None
        self._signature = signature
        try:
            core = PredictorCore.from_paths(paths)
        except ModelFileError as error:
            self.error = str(error)
            raise
        self.error = ''
        return core


class TapSequence:
    """Gaps in tap ids, which one tracker numbers consecutively: taps lost on the way."""

    def __init__(self):
        self.last: int | None = None
        self.gaps = 0
        self.missing = 0
        self.restarts = 0

    def observe(self, tap_id: int) -> int:
        """How many ids were skipped just before ``tap_id`` (0 when it follows the last)."""
        last, self.last = self.last, tap_id
        if last is None or tap_id == last + 1:
            return 0
        if tap_id <= last:  # the tracker started again (or sent an id twice)
            self.restarts += 1
            return 0
        self.gaps += 1
        self.missing += tap_id - last - 1
        return tap_id - last - 1


@dataclass
class Outcome:
    """What handling one tap gave: the estimates to publish (None: answer nothing) and a
    line to log now ('' when none is due; ``error`` for an internal error)."""

    estimates: list[Estimate] | None
    log: str = ''
    error: bool = False


class TapHandler:
    """One tap at a time: refusals counted by reason, tap-id gaps noted, nothing raised."""

    def __init__(self, core: PredictorCore | None = None):
        self.core = core
        self.health = HealthCounters()
        self.taps = TapSequence()
        self._errors = ErrorsOncePerKind(self.health)
        self._reported = (0, 0)

    def handle(self, tap_id: int, displacement, n_markers: int | None = None) -> Outcome:
        """Estimates for one tap, or None with the refusal counted (reason 'no_model' while
        there is no core; 'n_markers_mismatch' when ``n_markers`` disagrees with the length)."""
        note = ''
        try:
            missing = self.taps.observe(int(tap_id))
            if missing:
                note = f'{missing} tap(s) before tap {tap_id} never arrived (tap-id gap)'
            if self.core is None:
                raise InputRejected('no_model', f'no model loaded: {MAKE_MODELS}')
            if n_markers is not None and 2 * n_markers != len(displacement):
                raise InputRejected(
                    'n_markers_mismatch',
                    f'n_markers {n_markers} but {len(displacement)} displacement values',
                )
            (estimates,) = self.core.estimates(displacement)
        except InputRejected as rejected:
            due = self.health.reject(rejected.reason)
            lines = [note, f'tap {tap_id} rejected: {rejected}' if due else '']
            return Outcome(None, '; '.join(line for line in lines if line))
        except Exception as error:
            return self.internal_error(error)
        self.health.accept('taps')
        return Outcome(estimates, note)

    def internal_error(self, error: Exception) -> Outcome:
        """Count an exception while handling a tap (answered with nothing); its traceback is
        logged once per kind."""
        line = self._errors.record('a tap', error)
        return Outcome(None, line, error=bool(line))

    def status(self, source: ModelSource | None) -> tuple[str, str, dict]:
        """(level, message, values) for ~/status: WARN while there is no model (message
        'no model: ...' with how to make one), or when refusals or id gaps are new."""
        core = self.core
        values = {
            'models_loaded': 'true' if core else 'false',
            'models': core.model_id if core else '',
            'models_path': '' if source is None else str(source.spec),
            'models_error': '' if source is None else source.error,
            'input_length': core.input_length if core else '',
            'input_spread': ('stored' if core.spread_known else 'absolute bound') if core else '',
            'last_tap_id': '' if self.taps.last is None else self.taps.last,
            'tap_id_gaps': self.taps.gaps,
            'taps_missing': self.taps.missing,
            'tap_id_restarts': self.taps.restarts,
            **self.health.snapshot(),
        }
        rejected, gaps = self.health.total_rejected, self.taps.gaps
        new = (rejected, gaps) != self._reported
        self._reported = (rejected, gaps)
        if core is None:
            why = source.error if source is not None and source.error else 'none named'
            return 'warn', f'no model ({why}): {MAKE_MODELS}', values
        text = f'{sum(self.health.accepted.values())} taps predicted, {rejected} rejected'
        if gaps:
            text += f', {self.taps.missing} missing in {gaps} tap-id gap(s)'
        return ('warn' if new else 'ok'), text, values

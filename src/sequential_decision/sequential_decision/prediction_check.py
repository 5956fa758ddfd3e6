"""Which predictions the decision may use: one check per rule, each with its reason (ROS-free).

A prediction (``TactilePrediction.estimates``, SI units) is used only when every estimate
is whole: a known quantity named once, in its SI unit, with finite summaries and a mixture
whose weights, means and sigmas have one entry per component (1 to ``MAX_COMPONENTS``),
finite, weights non-negative and not all zero, sigmas positive, and means and sigmas
within ``SI_BOUNDS`` (far beyond any contact, short of overflow in the unit conversion).
Anything else raises ``PredictionRefused`` with one of ``REASONS``; the node counts it on
``~/status`` (``rejected.prediction.<reason>``) and, for the tap an episode awaits, fails
that tap (retried or given up with the reason). Works on any objects with the message's
attribute names, so it is tested without rclpy.
"""

from __future__ import annotations

import math

import numpy as np
from mdn_perception.data import QUANTITIES as SPECS
from mdn_perception.mixture import Mixture

from .fusion import PERIODS

#: Components per mixture: an MDN has a handful; more is a broken or hostile sender.
MAX_COMPONENTS = 64
#: Largest |mean| and sigma accepted per quantity, SI (m, rad, LROC).
SI_BOUNDS = {'position': 1.0, 'orientation': 10.0, 'curvature': 10.0}
#: Message (SI) -> paper units, per quantity.
TO_PAPER_UNITS = {name: 1.0 / spec.si_scale for name, spec in SPECS.items()}
#: Why a prediction was refused (the counter keys).
REASONS = (
    'no_estimates',
    'unknown_quantity',
    'duplicate_quantity',
    'wrong_unit',
    'missing_quantity',
    'not_finite',
    'mismatched_mixture',
    'empty_mixture',
    'oversized_mixture',
    'bad_weight',
    'bad_sigma',
    'out_of_range',
    'unknown_tap',
)


class PredictionRefused(ValueError):
    """A prediction the decision cannot use; ``reason`` is one of ``REASONS``."""

    def __init__(self, reason: str, detail: str):
        super().__init__(detail)
        self.reason = reason


def _mixture(estimate, period: float | None) -> Mixture:
    """One estimate's mixture in the paper's units, or PredictionRefused."""
    name = estimate.name
    summaries = (estimate.mode, estimate.mean, estimate.std, estimate.entropy)
    if not all(math.isfinite(v) for v in summaries):
        raise PredictionRefused('not_finite', f'{name}: mode, mean, std or entropy not finite')
    m = estimate.mixture
    lengths = (len(m.weights), len(m.means), len(m.sigmas))
    if len(set(lengths)) != 1:
        raise PredictionRefused(
            'mismatched_mixture', f'{name}: {lengths} weights, means and sigmas'
        )
    if lengths[0] == 0:
        raise PredictionRefused('empty_mixture', f'{name}: a mixture with no component')
    if lengths[0] > MAX_COMPONENTS:
        raise PredictionRefused(
            'oversized_mixture', f'{name}: {lengths[0]} components (at most {MAX_COMPONENTS})'
        )
    weights, means, sigmas = (np.asarray(v, dtype=float) for v in (m.weights, m.means, m.sigmas))
    if not (np.all(np.isfinite(weights)) and np.all(np.isfinite(means))):
        raise PredictionRefused('not_finite', f'{name}: weights or means not finite')
    if not np.all(np.isfinite(sigmas)):
        raise PredictionRefused('not_finite', f'{name}: sigmas not finite')
    if np.any(weights < 0) or not weights.sum() > 0:
        raise PredictionRefused('bad_weight', f'{name}: weights negative or all zero')
    if np.any(sigmas <= 0):
        raise PredictionRefused('bad_sigma', f'{name}: sigmas must be positive')
    bound = SI_BOUNDS[name]
    if np.any(np.abs(means) > bound) or np.any(sigmas > bound):
        raise PredictionRefused(
            'out_of_range', f'{name}: means or sigmas beyond {bound:g} {SPECS[name].si_unit}'
        )
    scale = TO_PAPER_UNITS[name]
    return Mixture([weights], [means * scale], [sigmas * scale], period=period)


def prediction_mixtures(estimates, required=(), periods=None) -> dict[str, Mixture]:
    """Each estimate's mixture (paper units) by quantity, with the quantity's period in
    ``periods`` (the models' label periods: ``AmbiguityMap.periods``; a quantity not in it,
    or None given: ``fusion.PERIODS``); PredictionRefused when any is not whole or a
    ``required`` quantity is missing."""
    periods = {**PERIODS, **(periods or {})}
    if not estimates:
        raise PredictionRefused('no_estimates', 'the prediction holds no estimate')
    mixtures = {}
    for estimate in estimates:
        name = estimate.name
        if name not in SPECS:
            raise PredictionRefused(
                'unknown_quantity', f'unknown quantity {name!r}; expected one of {tuple(SPECS)}'
            )
        if name in mixtures:
            raise PredictionRefused('duplicate_quantity', f'{name} estimated twice')
        if estimate.unit != SPECS[name].si_unit:
            raise PredictionRefused(
                'wrong_unit', f'{name} in {estimate.unit!r}, expected {SPECS[name].si_unit!r}'
            )
        mixtures[name] = _mixture(estimate, periods[name])
    missing = [q for q in required if q not in mixtures]
    if missing:
        raise PredictionRefused('missing_quantity', f'no {", ".join(missing)} estimate')
    return mixtures

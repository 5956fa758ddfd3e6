"""Calibrating a trained MDN's spread: one sigma temperature per model (ROS-free, numpy).

Trained MDNs predicted components that were too wide: before calibration the
committed experiment's 90 % central intervals covered 96-99 % of the test truths
and its 50 % intervals 63-78 % (dropout, off at prediction time, is one cause;
orientation models without dropout still want factors of 0.6-0.7). Temperature
scaling (the regression form of Guo et al. 2017, "On calibration of modern
neural networks") multiplies every component's sigma by one factor fitted on
held-out taps to maximise their log-likelihood. Weights and means, and so the
modes and their errors, stay as they are; a wrong shape (misplaced weights)
is not corrected, only the overall width.
"""

from __future__ import annotations

import math

import numpy as np

from .mixture import Mixture

#: The factors searched: wider than any fit seen (0.4-1.1), narrow enough to stay sane.
SCALE_BOUNDS = (1.0 / 8.0, 8.0)
_GRID_POINTS = 41
_GOLDEN_STEPS = 40
_INVERSE_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


def mean_log_likelihood(mixture: Mixture, y, factor: float) -> float:
    """Mean log-likelihood of ``y`` under ``mixture`` with its sigmas times ``factor``."""
    return float(np.mean(mixture.widened(factor).log_likelihood(y)))


def fit_sigma_scale(mixture: Mixture, y) -> float:
    """The sigma factor in ``SCALE_BOUNDS`` that maximises the mean log-likelihood of ``y``.

    A grid over the factor's logarithm finds the best neighbourhood, then golden-section
    search refines it (the likelihood of a mixture need not be unimodal in the factor).
    """
    y = np.asarray(y, dtype=float).reshape(-1)
    if len(y) != len(mixture) or len(y) == 0:
        raise ValueError(f'need one truth per mixture row: {len(y)} truths, {len(mixture)} rows')
    if not np.all(np.isfinite(y)):
        raise ValueError('calibration truths contain NaN or inf')

    def score(log_factor: float) -> float:
        return mean_log_likelihood(mixture, y, math.exp(log_factor))

    grid = np.linspace(math.log(SCALE_BOUNDS[0]), math.log(SCALE_BOUNDS[1]), _GRID_POINTS)
    best = int(np.argmax([score(g) for g in grid]))
    lo, hi = grid[max(best - 1, 0)], grid[min(best + 1, len(grid) - 1)]
    left = hi - _INVERSE_GOLDEN * (hi - lo)
    right = lo + _INVERSE_GOLDEN * (hi - lo)
    score_left, score_right = score(left), score(right)
    for _ in range(_GOLDEN_STEPS):
        if score_left >= score_right:
            hi, right, score_right = right, left, score_left
            left = hi - _INVERSE_GOLDEN * (hi - lo)
            score_left = score(left)
        else:
            lo, left, score_left = left, right, score_right
            right = lo + _INVERSE_GOLDEN * (hi - lo)
            score_right = score(right)
    return math.exp(0.5 * (lo + hi))

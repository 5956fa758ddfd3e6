"""How good a model's predictions are, in the paper's units (mm, deg, LROC); ROS-free, numpy.

The scores of the paper's experiment and of the issue's goals:

- RMS errors, orientation both linear (as the paper: -90 and +90 deg are far apart) and
  wrap-aware (errors taken modulo 180 deg, where -90 and +90 deg are the same ridge);
- the sequential-decision curve: reject a tap whose uncertainty (entropy) exceeds a threshold,
  and see the RMS error of the accepted taps and the rejection rate against the threshold;
  the rejection needed to reach a target RMS; the RMS left after rejecting a given fraction;
- ROC AUC of an uncertainty for flagging aliased taps (Mann-Whitney, ties counted as half);
- test negative log-likelihood and the coverage of central intervals against their levels;
- RMS per group (per stimulus).

Everything takes plain arrays of shape (N,) so it does not care which model made them;
``score_mixture`` gathers the scores of one ``Mixture`` (see mixture.py) against the truth.
Signed errors are ``mixture.difference`` (the short way round the circle with a period).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import rankdata

from .mixture import difference

INTERVAL_LEVELS = (0.5, 0.9)


def _vector(values, name: str) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.ndim != 1:
        raise ValueError(f'{name} must be one-dimensional, got shape {array.shape}')
    return array


def _same_length(**arrays: np.ndarray) -> int:
    lengths = {name: len(array) for name, array in arrays.items()}
    if len(set(lengths.values())) != 1:
        raise ValueError(f'arrays differ in length: {lengths}')
    return next(iter(lengths.values()))


def rms(error) -> float:
    """Root mean square of an error vector (nan for an empty one)."""
    error = _vector(error, 'error')
    return float(np.sqrt(np.mean(error**2))) if error.size else float('nan')


def rms_by_group(error, groups) -> dict[int, float]:
    """RMS error per group label (e.g. per stimulus), keys in ascending order."""
    error = _vector(error, 'error')
    groups = np.asarray(groups)
    _same_length(error=error, groups=groups)
    return {int(g): rms(error[groups == g]) for g in np.unique(groups)}


@dataclass
class RejectionCurve:
    """RMS of the accepted taps and the rejection rate, for thresholds on an uncertainty.

    A tap is accepted when its uncertainty is at most the threshold. ``rms`` is nan where no
    tap is accepted.
    """

    thresholds: np.ndarray
    rms: np.ndarray
    rejection: np.ndarray

    def as_dict(self) -> dict:
        return {
            'thresholds': self.thresholds.tolist(),
            'rms': self.rms.tolist(),
            'rejection': self.rejection.tolist(),
        }


def _scored_pair(error, uncertainty) -> tuple[np.ndarray, np.ndarray]:
    """``error`` and ``uncertainty`` as checked vectors: same length, some taps, finite
    uncertainty."""
    error = _vector(error, 'error')
    uncertainty = _vector(uncertainty, 'uncertainty')
    _same_length(error=error, uncertainty=uncertainty)
    if error.size == 0:
        raise ValueError('no taps to score')
    if not np.all(np.isfinite(uncertainty)):
        raise ValueError('uncertainty has non-finite values')
    return error, uncertainty


def _sorted_cumulative(error, uncertainty):
    """Uncertainties ascending, and the squared-error sums of the taps up to each one."""
    error, uncertainty = _scored_pair(error, uncertainty)
    order = np.argsort(uncertainty, kind='stable')
    return uncertainty[order], np.cumsum(error[order] ** 2)


def _accepted_counts(sorted_uncertainty, thresholds) -> np.ndarray:
    return np.searchsorted(sorted_uncertainty, thresholds, side='right')


def rejection_curve(error, uncertainty, thresholds=None, n_thresholds: int = 200):
    """The sequential-decision curve over ``thresholds`` (default: evenly spaced over the
    range of ``uncertainty``, ``n_thresholds`` of them)."""
    sorted_u, cumulative = _sorted_cumulative(error, uncertainty)
    if thresholds is None:
        thresholds = np.linspace(sorted_u[0], sorted_u[-1], n_thresholds)
    thresholds = _vector(thresholds, 'thresholds')
    accepted = _accepted_counts(sorted_u, thresholds)
    total = sorted_u.size
    with np.errstate(invalid='ignore', divide='ignore'):
        sums = np.where(accepted > 0, cumulative[np.maximum(accepted - 1, 0)], np.nan)
        curve_rms = np.sqrt(sums / accepted)
    return RejectionCurve(thresholds, curve_rms, 1.0 - accepted / total)


def rms_after_rejecting(error, uncertainty, fraction: float) -> float:
    """RMS of the taps left after rejecting the ``fraction`` with the highest uncertainty."""
    return rms(kept_after_rejecting(error, uncertainty, fraction))


def mae(error) -> float:
    """Mean absolute error (nan for an empty one)."""
    error = _vector(error, 'error')
    return float(np.mean(np.abs(error))) if error.size else float('nan')


def kept_after_rejecting(error, uncertainty, fraction: float) -> np.ndarray:
    """The errors of the taps left after rejecting the ``fraction`` of highest uncertainty
    (ties broken by tap order, so exactly round(fraction * N) taps are rejected)."""
    if not 0.0 <= fraction < 1.0:
        raise ValueError(f'fraction must be in [0, 1), got {fraction}')
    error, uncertainty = _scored_pair(error, uncertainty)
    keep = error.size - int(round(fraction * error.size))
    return error[np.argsort(uncertainty, kind='stable')[:keep]]


@dataclass
class BinnedErrors:
    """Errors grouped by bins of one label: the tap count, MAE and RMS in each bin."""

    edges: np.ndarray  # bin edges (len = bins + 1), or the category values for ``categorical``
    count: np.ndarray
    mae: np.ndarray
    rms: np.ndarray
    categorical: bool = False

    def as_dict(self) -> dict:
        key = 'values' if self.categorical else 'edges'
        return {
            key: self.edges.tolist(),
            'count': self.count.tolist(),
            'mae': self.mae.tolist(),
            'rms': self.rms.tolist(),
        }


def binned_errors(error, label, bins: int = 10, categorical: bool = False) -> BinnedErrors:
    """MAE and RMS of ``error`` in ``bins`` equal-width bins of ``label`` (or per distinct value
    of a ``categorical`` label such as the stimulus); empty bins hold nan."""
    error = _vector(error, 'error')
    label = _vector(label, 'label')
    _same_length(error=error, label=label)
    if categorical:
        edges = np.unique(label)
        index = np.searchsorted(edges, label)
        n_bins = edges.size
    else:
        low, high = float(np.min(label)), float(np.max(label))
        edges = np.linspace(low, high if high > low else low + 1.0, bins + 1)
        index = np.clip(np.searchsorted(edges, label, side='right') - 1, 0, bins - 1)
        n_bins = bins
    groups = [error[index == b] for b in range(n_bins)]
    return BinnedErrors(
        edges=edges,
        count=np.array([g.size for g in groups]),
        mae=np.array([mae(g) for g in groups]),
        rms=np.array([rms(g) for g in groups]),
        categorical=categorical,
    )


@dataclass
class TargetRejection:
    """The least rejection (by an uncertainty threshold) that brings the RMS to ``target``."""

    target: float
    reached: bool
    rejection: float  # fraction of taps rejected (nan if not reached)
    threshold: float  # the largest threshold that reaches the target (nan if not reached)
    rms: float  # RMS of the accepted taps at that threshold (nan if not reached)

    def as_dict(self) -> dict:
        return {key: getattr(self, key) for key in self.__dataclass_fields__}


def rejection_for_target(error, uncertainty, target: float) -> TargetRejection:
    """The threshold that accepts the most taps while their RMS is at most ``target``.

    Only thresholds a robot could set are considered: each accepts every tap whose uncertainty
    is at most it, so taps of equal uncertainty are accepted or rejected together.
    """
    sorted_u, cumulative = _sorted_cumulative(error, uncertainty)
    total = sorted_u.size
    last_of_value = np.flatnonzero(np.append(sorted_u[1:] != sorted_u[:-1], True))
    counts = last_of_value + 1
    accepted_rms = np.sqrt(cumulative[last_of_value] / counts)
    feasible = np.flatnonzero(accepted_rms <= target)
    if feasible.size == 0:
        nan = float('nan')
        return TargetRejection(float(target), False, nan, nan, nan)
    best = feasible[-1]
    return TargetRejection(
        float(target),
        True,
        float(1.0 - counts[best] / total),
        float(sorted_u[last_of_value[best]]),
        float(accepted_rms[best]),
    )


def roc_auc(scores, positives) -> float:
    """Area under the ROC curve of ``scores`` for telling ``positives`` (bool) from the rest.

    The probability that a random positive scores higher than a random negative, ties counting
    one half (the Mann-Whitney U statistic over the product of the class sizes).
    """
    scores = _vector(scores, 'scores')
    positives = np.asarray(positives, dtype=bool)
    _same_length(scores=scores, positives=positives)
    n_positive = int(positives.sum())
    n_negative = positives.size - n_positive
    if n_positive == 0 or n_negative == 0:
        raise ValueError(
            f'ROC AUC needs both classes; got {n_positive} positive, {n_negative} negative'
        )
    ranks = rankdata(scores)
    u_statistic = ranks[positives].sum() - n_positive * (n_positive + 1) / 2.0
    return float(u_statistic / (n_positive * n_negative))


def score_mixture(mixture, truth, wrap_period: float | None = None) -> dict:
    """The scores of one predicted ``Mixture`` against ``truth`` (paper units).

    Point predictions: the mode (the paper's: mean of the component of largest alpha/sigma)
    and the mean. ``wrap_period`` (orientation: 180 deg) adds wrap-aware RMS errors. NLL is
    the mean negative log-likelihood per tap (density per paper unit); coverage is of the
    central intervals at ``INTERVAL_LEVELS``.
    """
    truth = _vector(truth, 'truth')
    _same_length(truth=truth, mixture=np.empty(len(mixture)))
    points = {'mode': mixture.mode(), 'mean': mixture.mean()}
    scores = {}
    for name, point in points.items():
        scores[f'rms_{name}'] = rms(difference(point, truth, mixture.period))
        if wrap_period is not None:
            scores[f'rms_{name}_wrap'] = rms(difference(point, truth, wrap_period))
    scores['nll'] = float(-np.mean(mixture.log_likelihood(truth)))
    for level in INTERVAL_LEVELS:
        coverage = float(np.mean(mixture.covers(truth, level)))
        scores[f'coverage_{int(round(level * 100))}'] = coverage
    return scores

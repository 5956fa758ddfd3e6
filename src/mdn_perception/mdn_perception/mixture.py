"""Univariate Gaussian mixtures, one per row: the summaries the paper reads off an MDN.

ROS-free and torch-free (numpy, scipy.special). A ``Mixture`` holds ``weights``,
``means`` and ``sigmas`` shaped (N, K) in the quantity's units; every summary
returns an array of shape (N,). Formulas follow the paper's Appendix:

- conditional mean  mu = sum_i a_i mu_i
- conditional variance  sum_i a_i s_i^2 + sum_i a_i (mu_i - mu)^2
- mode: mean of the component maximising a_i / s_i (``mode``) or a_i
  (``mode_max_weight``); ``mode_numerical`` finds the highest peak of the density
- entropy (Huber et al. 2008, first-order, component-wise):
  H = -sum_i a_i log sum_j a_j N(mu_i; mu_j, s_j^2), in nats.

With ``period`` set (e.g. 180.0 for orientation in deg, where -90 and +90 are
the same ridge) each component is a wrapped normal on [-period/2, period/2):
densities, the CDF, entropy and intervals are taken on the circle, the mean is
the circular mean and the std the circular standard deviation
sqrt(-2 ln R) * period / (2 pi), which equals sigma for a single narrow
component.
"""

from __future__ import annotations

import numpy as np
from scipy.special import ndtr

_LOG_SQRT_2PI = 0.5 * np.log(2.0 * np.pi)
_BISECTION_STEPS = 60
_MEAN_SHIFT_STEPS = 50
_MODE_GRID = 256


def wrap(values, period: float | None):
    """``values`` mapped into [-period/2, period/2); unchanged when ``period`` is None."""
    values = np.asarray(values, dtype=float)
    if period is None:
        return values
    return (values + 0.5 * period) % period - 0.5 * period


def difference(estimate, truth, period: float | None = None):
    """Signed error ``estimate - truth``, taken the short way round the circle with a period."""
    return wrap(np.asarray(estimate, dtype=float) - np.asarray(truth, dtype=float), period)


def logsumexp(values: np.ndarray, axis: int) -> np.ndarray:
    """Stable log(sum(exp(values))) along ``axis`` (scipy's is slow on tiny arrays)."""
    peak = np.max(values, axis=axis, keepdims=True)
    peak = np.where(np.isfinite(peak), peak, 0.0)
    total = np.sum(np.exp(values - peak), axis=axis)
    with np.errstate(divide='ignore'):
        return np.log(total) + np.squeeze(peak, axis=axis)


def _normal_logpdf(y, mean, sigma):
    z = (y - mean) / sigma
    return -0.5 * z * z - np.log(sigma) - _LOG_SQRT_2PI


class Mixture:
    """A batch of N univariate Gaussian mixtures with K components each."""

    def __init__(self, weights, means, sigmas, period: float | None = None):
        weights = np.atleast_2d(np.asarray(weights, dtype=float))
        means = np.atleast_2d(np.asarray(means, dtype=float))
        sigmas = np.atleast_2d(np.asarray(sigmas, dtype=float))
        if not (weights.shape == means.shape == sigmas.shape) or weights.ndim != 2:
            raise ValueError(
                'weights, means and sigmas must share one (N, K) shape, got '
                f'{weights.shape}, {means.shape}, {sigmas.shape}'
            )
        if weights.shape[1] == 0:
            raise ValueError('a mixture needs at least one component')
        if not np.all(np.isfinite(weights)) or np.any(weights < 0):
            raise ValueError('mixture weights must be finite and non-negative')
        if not np.all(np.isfinite(means)):
            raise ValueError('mixture means must be finite')
        if not np.all(np.isfinite(sigmas)) or np.any(sigmas <= 0):
            raise ValueError('mixture sigmas must be finite and positive')
        if period is not None and not period > 0:
            raise ValueError(f'period must be positive or None, got {period!r}')
        totals = weights.sum(axis=1, keepdims=True)
        if np.any(totals <= 0):
            raise ValueError('mixture weights of a row must not all be zero')
        self.weights = weights / totals
        with np.errstate(divide='ignore'):
            self._log_weights = np.log(self.weights)
        self.period = None if period is None else float(period)
        self.means = wrap(means, self.period)
        self.sigmas = sigmas

    # -- container behaviour ------------------------------------------------------------------

    def __len__(self) -> int:
        return self.weights.shape[0]

    @property
    def n_components(self) -> int:
        return self.weights.shape[1]

    def __getitem__(self, index) -> Mixture:
        """Rows ``index``; an int gives a one-row Mixture."""
        return Mixture(
            self.weights[index], self.means[index], self.sigmas[index], period=self.period
        )

    def __repr__(self) -> str:
        period = '' if self.period is None else f', period={self.period:g}'
        return f'Mixture(N={len(self)}, K={self.n_components}{period})'

    @staticmethod
    def concatenate(mixtures) -> Mixture:
        """Rows of several mixtures with the same K and period, stacked."""
        mixtures = list(mixtures)
        periods = {m.period for m in mixtures}
        if len(periods) != 1:
            raise ValueError(f'cannot concatenate mixtures with periods {sorted(periods)}')
        return Mixture(
            np.concatenate([m.weights for m in mixtures]),
            np.concatenate([m.means for m in mixtures]),
            np.concatenate([m.sigmas for m in mixtures]),
            period=periods.pop(),
        )

    def scaled(self, factor: float) -> Mixture:
        """The same distribution in other units (y' = factor * y), e.g. mm -> m with 1e-3."""
        factor = float(factor)
        if not factor > 0:
            raise ValueError(f'scale factor must be positive, got {factor}')
        period = None if self.period is None else self.period * factor
        return self._with(self.means * factor, self.sigmas * factor, period)

    def widened(self, factor: float) -> Mixture:
        """The same weights and means with every sigma times ``factor`` (a sigma temperature)."""
        factor = float(factor)
        if not (np.isfinite(factor) and factor > 0):
            raise ValueError(f'sigma factor must be positive and finite, got {factor}')
        return self._with(self.means, self.sigmas * factor, self.period)

    def _with(self, means, sigmas, period) -> Mixture:
        """These weights with other (already valid) means, sigmas and period: no re-checks."""
        other = object.__new__(Mixture)
        other.weights, other._log_weights = self.weights, self._log_weights
        other.means, other.sigmas, other.period = means, sigmas, period
        return other

    # -- densities ------------------------------------------------------------------------------

    def _wraps(self) -> np.ndarray:
        """Integer shifts k of the wrapped normal's sum over y + k * period."""
        if self.period is None:
            return np.zeros(1)
        reach = int(np.ceil(6.0 * float(self.sigmas.max()) / self.period)) + 1
        return np.arange(-min(reach, 64), min(reach, 64) + 1, dtype=float)

    def _component_logpdf(self, y):
        """log N_i(y) per row, component and point: y (N, G) -> (N, G, K)."""
        y = y[:, :, None]
        mean = self.means[:, None, :]
        sigma = self.sigmas[:, None, :]
        if self.period is None:
            return _normal_logpdf(y, mean, sigma)
        shifts = self._wraps() * self.period
        terms = _normal_logpdf(y[..., None] + shifts, mean[..., None], sigma[..., None])
        return logsumexp(terms, axis=-1)

    def _grid(self, y) -> np.ndarray:
        """Points as (N, G): a scalar or a (G,) grid is shared by every row."""
        y = np.asarray(y, dtype=float)
        if y.ndim < 2:
            y = np.broadcast_to(np.atleast_1d(y), (len(self), y.size))
        if y.ndim != 2 or y.shape[0] != len(self):
            raise ValueError(f'points must be (G,) or (N, G); got {y.shape} for N={len(self)}')
        return wrap(y, self.period)

    def log_pdf(self, y_grid) -> np.ndarray:
        """log p(y) at ``y_grid`` ((G,) shared by all rows, or (N, G)); shape (N, G)."""
        log_weights = self._log_weights[:, None, :]
        return logsumexp(self._component_logpdf(self._grid(y_grid)) + log_weights, axis=-1)

    def pdf(self, y_grid) -> np.ndarray:
        """p(y) on a grid: ``y_grid`` (G,) shared by all rows or (N, G); returns (N, G)."""
        return np.exp(self.log_pdf(y_grid))

    def log_likelihood(self, y) -> np.ndarray:
        """log p(y_n) of each row's own truth ``y`` (N,); shape (N,)."""
        y = np.asarray(y, dtype=float).reshape(len(self), 1)
        y = wrap(y, self.period)
        return logsumexp(self._component_logpdf(y)[:, 0, :] + self._log_weights, axis=-1)

    def cdf(self, y) -> np.ndarray:
        """P(Y <= y_n) per row (N,); on the circle, mass from -period/2 up to wrap(y)."""
        y = np.asarray(y, dtype=float).reshape(len(self), 1)
        if self.period is None:
            return np.sum(self.weights * ndtr((y - self.means) / self.sigmas), axis=1)
        return self._circular_cdf(wrap(y[:, 0], self.period), -0.5 * self.period)

    def _circular_cdf(self, y, start):
        """Mass of each row on the arc from ``start`` forward to ``y``; y, start (N,) -> (N,)."""
        start = np.broadcast_to(np.asarray(start, dtype=float).reshape(-1), (len(self),))
        y = np.asarray(y, dtype=float).reshape(len(self))
        end = start + (y - start) % self.period
        shifts = self._wraps() * self.period  # (W,)
        sigma = self.sigmas[..., None]
        upper = (end[:, None, None] + shifts - self.means[..., None]) / sigma
        lower = (start[:, None, None] + shifts - self.means[..., None]) / sigma
        mass = (ndtr(upper) - ndtr(lower)).sum(axis=-1)
        return np.sum(self.weights * mass, axis=1)

    # -- point summaries ------------------------------------------------------------------------

    def _resultant(self) -> np.ndarray:
        """E[exp(i 2 pi Y / period)] per row (circular first moment)."""
        omega = 2.0 * np.pi / self.period
        damping = np.exp(-0.5 * (omega * self.sigmas) ** 2)
        return np.sum(self.weights * damping * np.exp(1j * omega * self.means), axis=1)

    def mean(self) -> np.ndarray:
        """Conditional mean sum_i a_i mu_i (the circular mean with a period)."""
        if self.period is None:
            return np.sum(self.weights * self.means, axis=1)
        return wrap(np.angle(self._resultant()) * self.period / (2.0 * np.pi), self.period)

    def variance(self) -> np.ndarray:
        """Within- plus between-component variance; with a period, the circular std squared."""
        if self.period is None:
            mean = self.mean()[:, None]
            within = np.sum(self.weights * self.sigmas**2, axis=1)
            between = np.sum(self.weights * (self.means - mean) ** 2, axis=1)
            return within + between
        resultant = np.clip(np.abs(self._resultant()), 1e-300, 1.0)
        return -2.0 * np.log(resultant) * (self.period / (2.0 * np.pi)) ** 2

    def std(self) -> np.ndarray:
        """Square root of ``variance()``."""
        return np.sqrt(self.variance())

    def mode(self) -> np.ndarray:
        """The paper's approximate mode: mean of the component maximising a_i / s_i."""
        best = np.argmax(self.weights / self.sigmas, axis=1)
        return self.means[np.arange(len(self)), best]

    def mode_max_weight(self) -> np.ndarray:
        """The paper's alternative: mean of the most probable component (max a_i)."""
        best = np.argmax(self.weights, axis=1)
        return self.means[np.arange(len(self)), best]

    def mode_numerical(self) -> np.ndarray:
        """The highest peak of the density: a grid search refined by mean-shift steps."""
        if self.period is None:
            lo = np.min(self.means - 4.0 * self.sigmas, axis=1, keepdims=True)
            hi = np.max(self.means + 4.0 * self.sigmas, axis=1, keepdims=True)
        else:
            lo = np.full((len(self), 1), -0.5 * self.period)
            hi = lo + self.period
        steps = np.linspace(0.0, 1.0, _MODE_GRID)[None, :]
        grid = lo + (hi - lo) * steps
        # Start mean-shift from the best grid point and from every component mean, then keep
        # whichever ends highest: mean-shift climbs monotonically to a local maximum.
        grid_best = grid[np.arange(len(self)), np.argmax(self.log_pdf(grid), axis=1)]
        starts = np.concatenate([grid_best[:, None], self.means], axis=1)
        for _ in range(_MEAN_SHIFT_STEPS):
            starts = self._mean_shift(starts)
        heights = self.log_pdf(starts)
        return starts[np.arange(len(self)), np.argmax(heights, axis=1)]

    def _mean_shift(self, y) -> np.ndarray:
        """One fixed-point step y <- sum_i r_i mu_i / s_i^2 / sum_i r_i / s_i^2 (rows, points)."""
        means = self.means[:, None, :]
        if self.period is not None:
            means = y[:, :, None] + wrap(means - y[:, :, None], self.period)
        precision = 1.0 / self.sigmas[:, None, :] ** 2
        log_r = self._log_weights[:, None, :] + _normal_logpdf(
            y[:, :, None], means, self.sigmas[:, None, :]
        )
        r = np.exp(log_r - log_r.max(axis=-1, keepdims=True)) * precision
        return wrap(np.sum(r * means, axis=-1) / np.sum(r, axis=-1), self.period)

    # -- uncertainty ----------------------------------------------------------------------------

    def entropy(self) -> np.ndarray:
        """Huber's approximation H = -sum_i a_i log sum_j a_j N(mu_i; mu_j, s_j^2), nats."""
        if self.period is None:  # the common case, without the general grid's overhead
            log_terms = self._log_weights[:, None, :] + _normal_logpdf(
                self.means[:, :, None], self.means[:, None, :], self.sigmas[:, None, :]
            )
            log_density_at_means = logsumexp(log_terms, axis=-1)
        else:
            log_density_at_means = self.log_pdf(self.means)
        return -np.sum(self.weights * log_density_at_means, axis=1)

    def interval(self, level: float) -> tuple[np.ndarray, np.ndarray]:
        """Central ``level`` interval (lo, hi) from the CDF, each (N,).

        With a period the circle is cut opposite the circular mean; then lo <= mean <= hi
        (unwrapped, hi - lo <= period), and ``covers`` tests a truth against it.
        """
        if not 0.0 < level < 1.0:
            raise ValueError(f'level must lie in (0, 1), got {level}')
        tail = 0.5 * (1.0 - level)
        if self.period is None:
            lo = np.min(self.means - 10.0 * self.sigmas, axis=1)
            hi = np.max(self.means + 10.0 * self.sigmas, axis=1)
            return self._quantile(tail, lo, hi), self._quantile(1.0 - tail, lo, hi)
        cut = self.mean() - 0.5 * self.period
        lo = self._circular_quantile(tail, cut)
        hi = self._circular_quantile(1.0 - tail, cut)
        return lo, hi

    def _quantile(self, probability: float, lo, hi) -> np.ndarray:
        """Bisection for F(y) = probability on [lo, hi] per row."""
        lo, hi = lo.copy(), hi.copy()
        for _ in range(_BISECTION_STEPS):
            middle = 0.5 * (lo + hi)
            below = self.cdf(middle) < probability
            lo = np.where(below, middle, lo)
            hi = np.where(below, hi, middle)
        return 0.5 * (lo + hi)

    def _circular_quantile(self, probability: float, cut) -> np.ndarray:
        """Bisection on the arc [cut, cut + period) for mass-from-cut = probability."""
        lo = cut.copy()
        hi = cut + self.period
        for _ in range(_BISECTION_STEPS):
            middle = 0.5 * (lo + hi)
            below = self._circular_cdf(middle, cut) < probability
            lo = np.where(below, middle, lo)
            hi = np.where(below, hi, middle)
        return 0.5 * (lo + hi)

    def covers(self, y, level: float) -> np.ndarray:
        """Whether each row's truth ``y`` lies in its central ``level`` interval; bool (N,)."""
        lo, hi = self.interval(level)
        y = np.asarray(y, dtype=float).reshape(len(self))
        if self.period is None:
            return (y >= lo) & (y <= hi)
        offset = (y - lo) % self.period
        return offset <= hi - lo

    # -- sampling (tests, Monte Carlo checks) ---------------------------------------------------

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` draws per row, shape (N, n) (wrapped into the period's range)."""
        cumulative = np.cumsum(self.weights, axis=1)
        u = rng.random((len(self), n))
        picks = np.minimum(
            (u[:, :, None] > cumulative[:, None, :]).sum(axis=-1), self.n_components - 1
        )
        rows = np.arange(len(self))[:, None]
        draws = self.means[rows, picks] + self.sigmas[rows, picks] * rng.standard_normal(u.shape)
        return wrap(draws, self.period)

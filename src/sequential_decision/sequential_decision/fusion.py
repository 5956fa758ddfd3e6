"""Fusing the taps of one episode into one posterior per quantity (ROS-free, numpy).

An episode is one decision about one contact; its frame is the first tap's
pose. The robot knows exactly how it moved between taps, so tap k, taken
after a move of ``dx_k`` mm across the ridges and ``dtheta_k`` deg of yaw,
predicts the label ``position_0 + dx_k`` and ``orientation_0 + dtheta_k``
(mod 180 deg): its mixture, evaluated at ``grid + shift``, is a likelihood
over the episode-frame value on the grid. The posterior is the product of
the taps' likelihoods on a fixed grid per quantity (the orientation grid is
a circle of period 180 deg, so the wrap is exact), each with a small uniform
floor so that one confidently wrong tap cannot zero out the truth. The
posterior leaves the loop as a mixture of a few Gaussians fitted to the grid
density (``grid_mixture``), so a decision carries what the loop believed.

Units are the paper's: position mm, orientation deg, curvature LROC.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from mdn_perception.data import QUANTITIES as SPECS
from mdn_perception.data import default_period
from mdn_perception.mixture import Mixture, wrap
from scipy.optimize import nnls

QUANTITIES = tuple(SPECS)
UNITS = {name: spec.unit for name, spec in SPECS.items()}
#: Each quantity's period where no model file declares one (``data.default_period``:
#: orientation 180 deg, a ridge); the loop takes the models' own (``loop_period``).
PERIODS = {name: default_period(name) for name in SPECS}
#: Weight of the uniform floor in each tap's likelihood (robustness to outliers).
OUTLIER_WEIGHT = 1e-6
#: The mixture a grid posterior leaves the loop as: at most this many components, each as
#: wide as its neighbours' spacing times SPREAD before EM_STEPS refine them.
POSTERIOR_COMPONENTS = 16
SPREAD = 1.5
EM_STEPS = 3
#: The fit works on at most this many cells (a wide posterior's points merged).
FIT_POINTS = 150
#: Grid points below this fraction of the peak are left out of the fit (the floors' tails).
SUPPORT_FRACTION = 1e-5


@dataclass(frozen=True)
class Grid:
    """Evaluation points of one quantity: [lo, hi] (linear) or [lo, lo + period) (circle)."""

    lo: float
    hi: float
    step: float
    period: float | None = None

    @property
    def points(self) -> np.ndarray:
        if self.period is not None:
            return self.lo + self.step * np.arange(int(round(self.period / self.step)))
        return np.linspace(self.lo, self.hi, int(round((self.hi - self.lo) / self.step)) + 1)


#: Position spans the start offsets (+/-15 mm) plus any move inside a stimulus block.
GRIDS = {
    'position': Grid(-45.0, 45.0, 0.1),
    'orientation': Grid(-90.0, 90.0, 0.25, period=180.0),
    'curvature': Grid(-1.5, 3.5, 0.01),
}


@dataclass(frozen=True)
class Estimate:
    """One quantity's estimate in the paper's units, with its uncertainty."""

    name: str
    mode: float
    mean: float
    std: float
    entropy: float  # nats
    mixture: Mixture  # one row: a tap's own mixture, or the fitted grid posterior

    @property
    def unit(self) -> str:
        return UNITS[self.name]

    @classmethod
    def from_mixture(cls, name: str, mixture: Mixture) -> Estimate:
        """The summaries the paper reads off one mixture row."""
        return cls(
            name=name,
            mode=float(mixture.mode()[0]),
            mean=float(mixture.mean()[0]),
            std=float(mixture.std()[0]),
            entropy=float(mixture.entropy()[0]),
            mixture=mixture,
        )


def loop_period(name: str, declared: float | None = None) -> float | None:
    """The period the loop works with for ``name``: the one a model file declares
    (``TrainedModel.label_period``), else the quantity's default (``PERIODS``). The episode
    works on the circle for orientation whatever a model's own output mode, so a linear
    orientation model gets the default too."""
    return declared if declared is not None else PERIODS[name]


def grids_for(periods: dict) -> dict:
    """The posterior grids for quantities with these periods: a periodic quantity's a circle
    of its period (its default grid's step), the others the defaults."""
    grids = dict(GRIDS)
    for name, period in periods.items():
        if period is not None and period != GRIDS[name].period:
            grids[name] = Grid(-period / 2, period / 2, GRIDS[name].step, period=period)
    return grids


def on_episode_circle(name: str, mixture: Mixture, period: float | None = None) -> Mixture:
    """A model's mixture with the loop's period for it (``loop_period`` of ``period``, the
    model file's; a linear orientation model's output is put on the circle too)."""
    period = loop_period(name, period)
    if mixture.period == period:
        return mixture
    return Mixture(mixture.weights, mixture.means, mixture.sigmas, period=period)


def shift_mixture(mixture: Mixture, shift: float) -> Mixture:
    """A tap's mixture over its label, moved to the episode frame (value - shift)."""
    return Mixture(mixture.weights, mixture.means - shift, mixture.sigmas, period=mixture.period)


def _unrolled_support(points: np.ndarray, p: np.ndarray, step: float, period: float | None):
    """The span of points holding the mass, in cells of at most ``FIT_POINTS`` (a circle cut
    at its least likely point and unrolled): (cell centres, normalised masses, cell width)."""
    x, w = points, p
    if period is not None:
        cut = points[np.argmin(p)]
        x = cut + (points - cut) % period
        order = np.argsort(x)
        x, w = x[order], w[order]
    held = np.flatnonzero(w >= w.max() * SUPPORT_FRACTION)
    x, w = x[held[0] : held[-1] + 1], w[held[0] : held[-1] + 1]
    factor = -(-len(x) // FIT_POINTS)
    if factor > 1:  # wide: neighbouring points merged into cells of `factor`
        pad = (-len(x)) % factor
        x = np.concatenate([x, x[-1] + step * np.arange(1, pad + 1)])
        w = np.concatenate([w, np.zeros(pad)])
        x, w, step = (
            x.reshape(-1, factor).mean(axis=1),
            w.reshape(-1, factor).sum(axis=1),
            step * factor,
        )
    return x, w / w.sum(), step


def grid_mixture(
    points: np.ndarray, p: np.ndarray, step: float, period: float | None = None
) -> Mixture:
    """A one-row mixture of at most ``POSTERIOR_COMPONENTS`` Gaussians reproducing a grid
    density (``p``: the mass at each of ``points``, spacing ``step``).

    Components sit at equal-mass quantiles of the support, each as wide as the spacing of
    its neighbours times ``SPREAD``; their weights are the non-negative least-squares fit
    of the grid masses; a few weighted EM steps then refine them (each variance plus a
    cell's own, step^2 / 12: the grid samples a smooth density). A circle's components are
    wrapped normals of the period.
    """
    x, w, step = _unrolled_support(points, p, step, period)
    k = max(1, min(POSTERIOR_COMPONENTS, len(x) // 2))
    means = np.interp((np.arange(k) + 0.5) / k, np.cumsum(w) - 0.5 * w, x)
    cell = step * step / 12.0
    if k > 1:
        gaps = np.diff(means)
        spacing = 0.5 * (np.concatenate([gaps[:1], gaps]) + np.concatenate([gaps, gaps[-1:]]))
        variances = (SPREAD * spacing) ** 2 + cell
    else:
        variances = np.array([np.sum(w * (x - means[0]) ** 2) + cell])
    design = np.exp(-0.5 * (x[:, None] - means) ** 2 / variances) * (
        step / np.sqrt(2.0 * np.pi * variances)
    )
    weights = nnls(design, w)[0]
    if not weights.sum() > 0:
        weights = np.ones(k)
    for _ in range(EM_STEPS):
        used = weights > 1e-12
        weights, means, variances = weights[used], means[used], variances[used]
        log_r = (
            np.log(weights) - 0.5 * np.log(variances) - 0.5 * (x[:, None] - means) ** 2 / variances
        )
        r = np.exp(log_r - log_r.max(axis=1, keepdims=True))
        r *= (w / r.sum(axis=1))[:, None]
        weights = r.sum(axis=0)
        means = (r.T @ x) / np.maximum(weights, 1e-300)
        variances = (
            np.einsum('gk,gk->k', r, (x[:, None] - means) ** 2) / np.maximum(weights, 1e-300)
            + cell
        )
    used = weights > 1e-12
    return Mixture([weights[used]], [means[used]], [np.sqrt(variances[used])], period=period)


def floored(log_pdf: np.ndarray, span: float) -> np.ndarray:
    """log of a density with the uniform floor of weight ``OUTLIER_WEIGHT`` over ``span``."""
    return np.logaddexp(np.log1p(-OUTLIER_WEIGHT) + log_pdf, np.log(OUTLIER_WEIGHT / span))


def single_tap_summaries(name: str, mixture: Mixture, chunk: int = 256) -> tuple:
    """Each row's posterior after one tap, as the fused policy sees it: (modes, entropies),
    the grid mode and exact differential entropy (nats) of ``QuantityPosterior`` with that
    tap alone, for many taps at once (the trust calibration's held-out taps)."""
    mixture = on_episode_circle(name, mixture, mixture.period)
    grid = grids_for({name: mixture.period})[name]
    points = grid.points
    span = grid.period if grid.period is not None else grid.hi - grid.lo
    modes, entropies = [], []
    for start in range(0, len(mixture), chunk):
        log_density = floored(mixture[start : start + chunk].log_pdf(points), span)
        log_density -= log_density.max(axis=1, keepdims=True)
        p = np.exp(log_density)
        norm = p.sum(axis=1, keepdims=True)
        # -sum p log p of the normalised mass, from the log density without a log of zero.
        entropy = np.log(norm[:, 0]) - np.sum(p * log_density, axis=1) / norm[:, 0]
        modes.append(points[np.argmax(p, axis=1)])
        entropies.append(entropy + np.log(grid.step))
    return np.concatenate(modes), np.concatenate(entropies)


class QuantityPosterior:
    """The product of the taps' likelihoods of one quantity on its grid (log domain)."""

    def __init__(self, name: str, grid: Grid | None = None):
        if name not in QUANTITIES:
            raise ValueError(f'unknown quantity {name!r}; expected one of {QUANTITIES}')
        self.name = name
        self.grid = grid or GRIDS[name]
        self.points = self.grid.points
        self.period = self.grid.period
        self.log_density = np.zeros(len(self.points))
        self.n_taps = 0
        self._probabilities = None

    @property
    def span(self) -> float:
        return self.grid.period if self.grid.period is not None else self.grid.hi - self.grid.lo

    def likelihood(self, mixture: Mixture, shift: float = 0.0) -> np.ndarray:
        """log of one tap's floored density at ``points + shift`` (G,)."""
        if len(mixture) != 1:
            raise ValueError(f'one tap has one mixture row, got {len(mixture)}')
        if mixture.period != self.period:
            raise ValueError(
                f'{self.name} mixture has period {mixture.period}, expected {self.period}'
            )
        return floored(mixture.log_pdf(self.points + shift), self.span)[0]

    def add(self, mixture: Mixture, shift: float = 0.0) -> None:
        """Multiply in one tap whose label is the episode-frame value plus ``shift``."""
        self.log_density = self.log_density + self.likelihood(mixture, shift)
        self.n_taps += 1
        self._probabilities = None

    def probabilities(self) -> np.ndarray:
        """Normalised probability mass per grid point (G,); computed once per tap added."""
        if self._probabilities is None:
            peak = self.log_density.max()
            p = np.exp(self.log_density - peak)
            self._probabilities = p / p.sum()
        return self._probabilities

    def estimate(self, full: bool = True) -> Estimate:
        """Mode, mean, std and differential entropy (nats) of the posterior, with the
        posterior as a fitted mixture (``full``) or, cheaper, one component at the mode."""
        if self.n_taps == 0:
            raise ValueError(f'no tap of {self.name} fused yet')
        p = self.probabilities()
        mode = float(self.points[np.argmax(p)])
        if self.period is None:
            mean = float(np.sum(p * self.points))
            std = float(np.sqrt(np.sum(p * (self.points - mean) ** 2)))
        else:
            angle = 2.0 * np.pi * self.points / self.period
            resultant = np.sum(p * np.exp(1j * angle))
            mean = float(wrap(np.angle(resultant) * self.period / (2.0 * np.pi), self.period))
            radius = np.clip(np.abs(resultant), 1e-300, 1.0)
            std = float(np.sqrt(-2.0 * np.log(radius)) * self.period / (2.0 * np.pi))
        nonzero = p[p > 0]
        entropy = float(-np.sum(nonzero * np.log(nonzero)) + np.log(self.grid.step))
        if full:
            mixture = grid_mixture(self.points, p, self.grid.step, self.period)
        else:
            mixture = Mixture([[1.0]], [[mode]], [[max(std, self.grid.step)]], period=self.period)
        return Estimate(self.name, mode, mean, std, entropy, mixture)


class EpisodeFusion:
    """Posteriors of every quantity over the taps of one episode."""

    def __init__(self, quantities=QUANTITIES, grids: dict | None = None):
        grids = grids or {}
        self.posteriors = {q: QuantityPosterior(q, grids.get(q)) for q in quantities}

    def add_tap(self, mixtures: dict[str, Mixture], dx_mm: float, dtheta_deg: float) -> None:
        """One tap's mixtures (label frame) after a move of (dx_mm, dtheta_deg) from the start."""
        shifts = {'position': dx_mm, 'orientation': dtheta_deg, 'curvature': 0.0}
        for name, posterior in self.posteriors.items():
            if name in mixtures:
                posterior.add(mixtures[name], shifts[name])

    def estimates(self, full: bool = True) -> dict[str, Estimate]:
        return {q: p.estimate(full) for q, p in self.posteriors.items() if p.n_taps}

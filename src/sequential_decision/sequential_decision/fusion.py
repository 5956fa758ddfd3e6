"""Fusing the taps of one episode into one posterior per quantity (ROS-free, numpy).

An episode is one decision about one contact; its frame is the first tap's
pose. The robot knows exactly how it moved between taps, so tap k, taken
after a move of ``dx_k`` mm across the ridges and ``dtheta_k`` deg of yaw,
predicts the label ``position_0 + dx_k`` and ``orientation_0 + dtheta_k``
(mod 180 deg): its mixture, evaluated at ``grid + shift``, is a likelihood
over the episode-frame value on the grid. The posterior is the product of
the taps' likelihoods on a fixed grid per quantity (the orientation grid is
a circle of period 180 deg, so the wrap is exact), each with a small uniform
floor so that one confidently wrong tap cannot zero out the truth.

Units are the paper's: position mm, orientation deg, curvature LROC.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from mdn_perception.data import QUANTITIES as SPECS
from mdn_perception.mixture import Mixture, wrap
from scipy.special import logsumexp

QUANTITIES = tuple(SPECS)
UNITS = {name: spec.unit for name, spec in SPECS.items()}
#: The episode works on the circle for orientation whatever a model's own output mode.
PERIODS = {name: spec.period for name, spec in SPECS.items()}
#: Weight of the uniform floor in each tap's likelihood (robustness to outliers).
OUTLIER_WEIGHT = 1e-6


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
    mixture: Mixture  # one row; a grid posterior is summarised as one component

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


def on_episode_circle(name: str, mixture: Mixture) -> Mixture:
    """A model's mixture with the quantity's period (a linear orientation model's too)."""
    if mixture.period == PERIODS[name]:
        return mixture
    return Mixture(mixture.weights, mixture.means, mixture.sigmas, period=PERIODS[name])


def shift_mixture(mixture: Mixture, shift: float) -> Mixture:
    """A tap's mixture over its label, moved to the episode frame (value - shift)."""
    return Mixture(mixture.weights, mixture.means - shift, mixture.sigmas, period=mixture.period)


class QuantityPosterior:
    """The product of the taps' likelihoods of one quantity on its grid (log domain)."""

    def __init__(self, name: str, grid: Grid | None = None):
        if name not in QUANTITIES:
            raise ValueError(f'unknown quantity {name!r}; expected one of {QUANTITIES}')
        self.name = name
        self.grid = grid or GRIDS[name]
        self.points = self.grid.points
        self.period = PERIODS[name]
        self.log_density = np.zeros(len(self.points))
        self.n_taps = 0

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
        log_pdf = mixture.log_pdf(self.points + shift)[0]
        return np.logaddexp(
            np.log1p(-OUTLIER_WEIGHT) + log_pdf, np.log(OUTLIER_WEIGHT / self.span)
        )

    def add(self, mixture: Mixture, shift: float = 0.0) -> None:
        """Multiply in one tap whose label is the episode-frame value plus ``shift``."""
        self.log_density = self.log_density + self.likelihood(mixture, shift)
        self.n_taps += 1

    def probabilities(self) -> np.ndarray:
        """Normalised probability mass per grid point (G,)."""
        return np.exp(self.log_density - logsumexp(self.log_density))

    def estimate(self) -> Estimate:
        """Mode, mean, std and differential entropy (nats) of the posterior."""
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
        summary = Mixture([[1.0]], [[mode]], [[max(std, self.grid.step)]], period=self.period)
        return Estimate(self.name, mode, mean, std, entropy, summary)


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

    def estimates(self) -> dict[str, Estimate]:
        return {q: p.estimate() for q, p in self.posteriors.items() if p.n_taps}

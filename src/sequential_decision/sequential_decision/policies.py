"""The three stopping-and-sampling policies of the sequential decision (ROS-free).

- ``paper``: the paper's rule. Accept when the latest tap's entropy of every
  chosen quantity is at or below its threshold; otherwise re-tap at a random
  location in the re-tap region.
- ``fused``: the paper's suggested improvement. Fuse every tap of the episode
  into one posterior (``fusion``) and accept on the posterior's entropy;
  re-tap at random like the paper.
- ``active``: fused, but the next tap goes where the model expects the least
  ambiguous tap under the current posterior (``ambiguity``).

Each gives up after ``max_taps`` taps with the reason. Entropies are nats in
the paper's units (mm, deg, LROC). The paper's thresholds are on its
(Huber) mixture entropy; the fused posterior's entropy is the exact
differential entropy of a grid density, which for a Gaussian is 0.5 nat
above Huber's value, so the fused policies have their own thresholds.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .ambiguity import AmbiguityMap
from .fusion import QUANTITIES, EpisodeFusion, Estimate, shift_mixture

POLICIES = ('paper', 'fused', 'active')
#: Differential entropy of a Gaussian minus Huber's first-order estimate, nats.
HUBER_GAP = 0.5
#: Spacing of the active policy's candidate moves across the ridge (mm).
CANDIDATE_STEP_MM = 0.5
#: Active policy: cost per mm of travel, only to break ties towards short moves.
TRAVEL_COST = 1e-3


def default_thresholds() -> dict:
    """The paper policy's thresholds (nats) that ``benchmarks/policies.py`` recommends for the
    MDNs ``tactile_ws/demo.sh`` trains (calibrated, taps over +/-20 mm): the loosest whose
    single-tap RMS error meets 0.7 mm and 3 deg (1.54 and 4.05 nats), rounded down."""
    return {'position': 1.5, 'orientation': 4.0, 'curvature': 0.0}


@dataclass
class PolicySettings:
    """What the decision needs to know; every field is a live parameter of the node."""

    policy: str = 'paper'
    quantities: tuple = ('position', 'orientation')
    thresholds: dict = field(default_factory=default_thresholds)
    fused_thresholds: dict = field(
        default_factory=lambda: {q: v + HUBER_GAP for q, v in default_thresholds().items()}
    )
    max_taps: int = 6
    region_mm: float = 5.0
    region_deg: float = 45.0
    #: fused/active: re-tap only where the next tap's position is, more likely than not,
    #: within +/- this of the crest (inside the models' training range, where they are
    #: unbiased), by the current posterior.
    trusted_range_mm: float = 12.0

    def validate(self) -> None:
        """Raise ValueError naming the bad field."""
        if self.policy not in POLICIES:
            raise ValueError(f'policy must be one of {POLICIES}, got {self.policy!r}')
        if not self.quantities:
            raise ValueError('at least one quantity must be chosen')
        for name in self.quantities:
            if name not in QUANTITIES:
                raise ValueError(f'unknown quantity {name!r}; expected one of {QUANTITIES}')
        for label, table in (
            ('thresholds', self.thresholds),
            ('fused_thresholds', self.fused_thresholds),
        ):
            for name in self.quantities:
                if name not in table or not np.isfinite(table[name]):
                    raise ValueError(f'{label} needs a finite value for {name}')
        if int(self.max_taps) < 1:
            raise ValueError(f'max_taps must be >= 1, got {self.max_taps}')
        if not (self.region_mm >= 0 and self.region_deg >= 0):
            raise ValueError('the re-tap region must have non-negative half-widths')
        if not self.trusted_range_mm > 0:
            raise ValueError('trusted_range_mm must be positive')


@dataclass(frozen=True)
class MoveBounds:
    """Moves from the episode's start the limits allow (mm across the ridge, deg of yaw)."""

    dx_lo: float
    dx_hi: float
    dtheta_lo: float
    dtheta_hi: float

    def contains(self, dx: float, dtheta: float) -> bool:
        return self.dx_lo <= dx <= self.dx_hi and self.dtheta_lo <= dtheta <= self.dtheta_hi


@dataclass(frozen=True)
class TapRecord:
    """One tap of an episode: its move from the start and its mixtures in the label frame."""

    tap_id: int
    dx_mm: float
    dtheta_deg: float
    mixtures: dict  # quantity -> one-row Mixture (paper units)


@dataclass(frozen=True)
class Verdict:
    """What to do after a tap: 'accept', 'retap' (to ``move``) or 'give_up'."""

    action: str
    estimates: dict  # quantity -> Estimate, episode frame
    reason: str
    move: tuple | None = None  # (dx_mm, dtheta_deg) from the start


def tap_estimates(tap: TapRecord) -> dict:
    """The tap's own estimates, shifted into the episode frame (the paper's policy)."""
    shifts = {'position': tap.dx_mm, 'orientation': tap.dtheta_deg, 'curvature': 0.0}
    return {
        name: Estimate.from_mixture(name, shift_mixture(mixture, shifts[name]))
        for name, mixture in tap.mixtures.items()
    }


def fuse(taps) -> EpisodeFusion:
    fusion = EpisodeFusion()
    for tap in taps:
        fusion.add_tap(tap.mixtures, tap.dx_mm, tap.dtheta_deg)
    return fusion


def _entropy_text(estimates: dict, quantities, thresholds, compare: str) -> str:
    parts = []
    for name in quantities:
        value, limit = estimates[name].entropy, thresholds[name]
        sign = '<=' if value <= limit else '>'
        if compare == 'all' or value > limit:
            parts.append(f'{name} {value:.2f} {sign} {limit:.2f}')
    return 'entropy ' + ', '.join(parts) + ' nats'


def random_move(bounds: MoveBounds, rng: np.random.Generator) -> tuple:
    return (
        float(rng.uniform(bounds.dx_lo, bounds.dx_hi)),
        float(rng.uniform(bounds.dtheta_lo, bounds.dtheta_hi)),
    )


def candidate_moves(bounds: MoveBounds) -> np.ndarray:
    """Moves across the ridge (mm) on a grid spanning the bounds."""
    n = int(np.floor((bounds.dx_hi - bounds.dx_lo) / CANDIDATE_STEP_MM)) + 1
    return bounds.dx_lo + CANDIDATE_STEP_MM * np.arange(n)


def trusted_moves(fusion: EpisodeFusion, bounds: MoveBounds, trusted_range_mm: float):
    """Candidate moves whose next tap is more likely than not inside the trusted range.

    Where none is, the candidates with the highest such probability.
    """
    position = fusion.posteriors['position']
    p = position.probabilities()
    candidates = candidate_moves(bounds)
    inside = np.array(
        [p[np.abs(position.points + dx) <= trusted_range_mm].sum() for dx in candidates]
    )
    keep = inside >= 0.5 if np.any(inside >= 0.5) else inside >= inside.max() - 1e-9
    return candidates[keep]


def fused_random_move(
    fusion: EpisodeFusion, bounds: MoveBounds, trusted_range_mm: float, rng
) -> tuple:
    """A random re-tap, drawn among the trusted moves (yaw uniform in the bounds)."""
    dx = float(rng.choice(trusted_moves(fusion, bounds, trusted_range_mm)))
    jitter = rng.uniform(-CANDIDATE_STEP_MM / 2, CANDIDATE_STEP_MM / 2)
    return (
        float(np.clip(dx + jitter, bounds.dx_lo, bounds.dx_hi)),
        float(rng.uniform(bounds.dtheta_lo, bounds.dtheta_hi)),
    )


def active_move(
    fusion: EpisodeFusion,
    ambiguity: AmbiguityMap,
    quantities,
    bounds: MoveBounds,
    last_dx: float,
    trusted_range_mm: float,
) -> tuple:
    """The trusted move across the ridge whose tap the model expects to be least ambiguous.

    For a candidate move dx the next tap's true position is position_0 + dx;
    its distribution is the current position posterior shifted by dx, and the
    curvature bin's is the curvature posterior's (uniform before any). The
    score is the sum over the chosen quantities of the map's mean entropy
    under that distribution. Yaw is kept (the map is over position and
    curvature only).
    """
    position = fusion.posteriors['position']
    p = position.probabilities()
    curvature = fusion.posteriors.get('curvature')
    if curvature is not None and curvature.n_taps:
        lroc_mass = ambiguity.lroc_mass(curvature.points, curvature.probabilities())
    else:
        lroc_mass = ambiguity.uniform_lroc_mass()
    candidates = trusted_moves(fusion, bounds, trusted_range_mm)
    scored = [name for name in quantities if name in ambiguity.mean_entropy]
    costs = []
    for dx in candidates:
        labels = position.points + dx
        cost = sum(ambiguity.expected_entropy(q, p, labels, lroc_mass) for q in scored)
        costs.append(cost + TRAVEL_COST * abs(dx - last_dx))
    dtheta = float(np.clip(0.0, bounds.dtheta_lo, bounds.dtheta_hi))
    return float(candidates[int(np.argmin(costs))]), dtheta


def decide(
    settings: PolicySettings,
    taps: list,
    bounds: MoveBounds,
    rng: np.random.Generator,
    ambiguity: AmbiguityMap | None = None,
) -> Verdict:
    """The policy's verdict after the latest of ``taps`` (oldest first)."""
    if not taps:
        raise ValueError('decide needs at least one tap')
    quantities = tuple(settings.quantities)
    missing = [q for q in quantities if q not in taps[-1].mixtures]
    if missing:
        raise ValueError(f'the prediction has no {", ".join(missing)} estimate')
    if settings.policy == 'paper':
        estimates, thresholds = tap_estimates(taps[-1]), settings.thresholds
        fusion = None
    else:
        fusion = fuse(taps)
        estimates, thresholds = fusion.estimates(), settings.fused_thresholds
    n = len(taps)
    if all(estimates[q].entropy <= thresholds[q] for q in quantities):
        text = _entropy_text(estimates, quantities, thresholds, 'all')
        return Verdict('accept', estimates, f'accepted after {n} tap(s): {text}')
    why = _entropy_text(estimates, quantities, thresholds, 'over')
    if n >= settings.max_taps:
        return Verdict('give_up', estimates, f'gave up after {n} tap(s) (max_taps): {why}')
    if settings.policy == 'active':
        if ambiguity is None:
            raise ValueError('the active policy needs an ambiguity map')
        move = active_move(
            fusion, ambiguity, quantities, bounds, taps[-1].dx_mm, settings.trusted_range_mm
        )
    elif settings.policy == 'fused':
        move = fused_random_move(fusion, bounds, settings.trusted_range_mm, rng)
    else:
        move = random_move(bounds, rng)
    return Verdict(
        'retap',
        estimates,
        f'{why}; re-tapping at {move[0]:+.1f} mm, {move[1]:+.1f} deg from the start',
        move,
    )


__all__ = [
    'POLICIES',
    'PolicySettings',
    'MoveBounds',
    'TapRecord',
    'Verdict',
    'decide',
    'tap_estimates',
    'fuse',
]

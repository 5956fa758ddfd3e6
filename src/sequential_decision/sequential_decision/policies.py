"""The three stopping-and-sampling policies of the sequential decision (ROS-free).

- ``paper``: the paper's rule. Accept when the latest tap's entropy of every
  chosen quantity is at or below its threshold; otherwise re-tap at a random
  location in the re-tap region.
- ``fused``: the paper's suggested improvement. Fuse every tap of the episode
  into one posterior (``fusion``) and accept on the posterior's entropy;
  re-tap at random like the paper.
- ``active``: fused, but the next tap goes where the posterior's expected
  entropy after it is lowest, simulated from the models' own predictive
  mixtures (``ambiguity``) under the current posterior; it may move further
  (``active_region_mm``), e.g. back onto the crest.

With ``flat_outcome`` any of them ends an episode with the verdict 'flat'
(nothing to localise: accepted, no position claimed) when the surface under
the tip is the flat stimulus with probability >= ``flat_threshold``: the
curvature posterior's (paper: the latest tap's) mass nearer the flat
stimulus's LROC than any ridge's. Each gives up after ``max_taps`` taps with
the reason. Entropies are nats in
the paper's units (mm, deg, LROC). The paper's thresholds are on its
(Huber) mixture entropy; the fused posterior's entropy is the exact
differential entropy of a grid density, which for a Gaussian is 0.5 nat
above Huber's value, so the fused policies have their own thresholds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from mdn_perception.data import FLAT_STIMULUS
from tactile_common.plate import Plate

from .ambiguity import AmbiguityMap
from .fusion import QUANTITIES, EpisodeFusion, Estimate, grids_for, shift_mixture

POLICIES = ('paper', 'fused', 'active')
#: What a verdict may say: localised ('accept'), nothing to localise ('flat'), or not yet.
ACTIONS = ('accept', 'flat', 'retap', 'give_up')
#: Differential entropy of a Gaussian minus Huber's first-order estimate, nats.
HUBER_GAP = 0.5
#: Spacing of the active policy's candidate moves across the ridge (mm).
CANDIDATE_STEP_MM = 0.5
#: Spacing of the active policy's candidate moves (mm): it scores each.
ACTIVE_STEP_MM = 1.0
#: Active policy: how sure the next tap must be to land inside the trusted range (it may
#: move far, and a tap beyond the models' range is confidently wrong).
ACTIVE_TRUST = 0.9
#: Active policy: cost per mm of travel, only to break ties towards short moves.
TRAVEL_COST = 1e-3
#: Active policy: truths drawn from the posterior per candidate move, the grids (mm, deg)
#: the expected entropy is scored on, and the least mass (of the peak's) a point keeps there.
HYPOTHESES = 32
SCORING_STEP = {'position': 0.5, 'orientation': 1.0}
SUPPORT = 1e-4


@lru_cache(maxsize=1)
def flat_lroc() -> float:
    """The curvature (LROC) above which a surface is nearer the flat stimulus than any ridge:
    halfway between the flat stimulus's label and the flattest ridge's (the plate's)."""
    lrocs = sorted(Plate.load().lrocs)
    flat = Plate.load().lroc(FLAT_STIMULUS)
    ridges = [v for v in lrocs if v < flat]
    return 0.5 * (flat + max(ridges))


def default_thresholds() -> dict:
    """The paper policy's thresholds (nats) that ``benchmarks/policies.py`` recommends for the
    MDNs ``tactile_ws/demo.sh`` trains (calibrated, taps over +/-20 mm): the loosest whose
    single-tap RMS error meets 0.7 mm and 3 deg (1.54 and 4.05 nats), rounded down."""
    return {'position': 1.5, 'orientation': 4.0, 'curvature': 0.0}


@dataclass
class PolicySettings:
    """What the decision needs to know; every field is a live parameter of the node."""

    policy: str = 'fused'
    quantities: tuple = ('position', 'orientation')
    thresholds: dict = field(default_factory=default_thresholds)
    fused_thresholds: dict = field(
        default_factory=lambda: {q: v + HUBER_GAP for q, v in default_thresholds().items()}
    )
    max_taps: int = 6
    region_mm: float = 8.0
    region_deg: float = 45.0
    #: fused/active: re-tap only where the next tap's position is, more likely than not,
    #: within +/- this of the crest (inside the models' training range, where they are
    #: unbiased), by the current posterior.
    trusted_range_mm: float = 8.0
    #: active: the moves across the ridge it chooses among (mm from the start, +/-).
    active_region_mm: float = 5.0
    #: End with 'flat' (nothing to localise) when P(flat surface) >= flat_threshold.
    flat_outcome: bool = True
    flat_threshold: float = 0.95
    #: fused/active with a trust calibration in the map: accept only under thresholds at
    #: which held-out taps in the estimate's region were wrong at most this often (1: off).
    trust_risk: float = 0.01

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
        if not self.active_region_mm >= 0:
            raise ValueError('active_region_mm must be non-negative')
        if not 0.5 <= self.flat_threshold <= 1.0:
            raise ValueError(f'flat_threshold must be in [0.5, 1], got {self.flat_threshold}')
        if not 0.0 <= self.trust_risk <= 1.0:
            raise ValueError(f'trust_risk must be in [0, 1], got {self.trust_risk}')

    def region(self) -> tuple:
        """The half-widths (mm, deg) of the moves the policy may choose or draw from."""
        reach = self.active_region_mm if self.policy == 'active' else self.region_mm
        return reach, self.region_deg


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
    """What to do after a tap: 'accept' (localised), 'flat' (nothing to localise: only the
    curvature estimate, no position or orientation claimed), 'retap' (to ``move``) or
    'give_up'. Final verdicts carry the full posteriors' mixtures, a re-tap one-component
    summaries."""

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
    """The taps' posteriors, each quantity on the grid of its mixtures' period (the models')."""
    fusion = EpisodeFusion(grids=grids_for({q: m.period for q, m in taps[0].mixtures.items()}))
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


def candidate_moves(bounds: MoveBounds, step: float = CANDIDATE_STEP_MM) -> np.ndarray:
    """Moves across the ridge (mm) on a grid of ``step`` spanning the bounds."""
    n = int(np.floor((bounds.dx_hi - bounds.dx_lo) / step)) + 1
    return bounds.dx_lo + step * np.arange(n)


def trusted_moves(
    fusion: EpisodeFusion,
    bounds: MoveBounds,
    trusted_range_mm: float,
    step: float = CANDIDATE_STEP_MM,
    confidence: float = 0.5,
):
    """Candidate moves whose next tap is inside the trusted range with at least
    ``confidence`` (by default: more likely than not).

    Where none is, the candidates with the highest such probability.
    """
    position = fusion.posteriors['position']
    cumulative = np.concatenate([[0.0], np.cumsum(position.probabilities())])
    candidates = candidate_moves(bounds, step)
    # Mass of the points x with -R <= x + dx <= R (the grid ascends).
    lo = np.searchsorted(position.points, -trusted_range_mm - candidates, side='left')
    hi = np.searchsorted(position.points, trusted_range_mm - candidates, side='right')
    inside = cumulative[hi] - cumulative[lo]
    sure = inside >= confidence
    keep = sure if np.any(sure) else inside >= inside.max() - 1e-9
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


def _coarse(posterior, step: float) -> tuple:
    """A posterior's mass on a grid of ``step`` (points, mass), for the active scoring."""
    grid = posterior.grid
    index = np.round((posterior.points - grid.lo) / step).astype(int)
    n = int(round(posterior.span / step)) + (grid.period is None)
    if grid.period is not None:
        index %= n
    mass = np.bincount(index, weights=posterior.probabilities(), minlength=n)
    return grid.lo + step * np.arange(n), mass


def _systematic(mass: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Indices drawn from ``mass`` at the quantiles ``u`` (deterministic, low variance)."""
    cumulative = np.cumsum(mass)
    return np.minimum(np.searchsorted(cumulative, u * cumulative[-1]), len(mass) - 1)


def expected_entropies(fusion: EpisodeFusion, ambiguity: AmbiguityMap, quantities, moves):
    """Expected posterior entropy (nats, summed over ``quantities``) after one more tap at
    each move across the ridge in ``moves`` (mm; yaw kept).

    ``HYPOTHESES`` truths (position, orientation, curvature level) are drawn from the
    current posteriors at fixed quantiles; for each, the tap at position + dx would deliver
    one of the map's kept mixtures of that level and true position, relative to the truth
    (beyond the map's positions, none: such a tap is taken to tell nothing); the current
    posterior times that likelihood has an entropy, on grids of ``SCORING_STEP``.
    """
    u = (np.arange(HYPOTHESES) + 0.5) / HYPOTHESES
    curvature = fusion.posteriors.get('curvature')
    if curvature is not None and curvature.n_taps:
        levels = ambiguity.level_mass(curvature.points, curvature.probabilities())
    else:
        levels = np.full(len(ambiguity.lroc_levels), 1.0 / len(ambiguity.lroc_levels))
    # Decorrelated quantiles per quantity (steps coprime to HYPOTHESES).
    level = _systematic(levels, u[(np.arange(HYPOTHESES) * 7) % HYPOTHESES])
    kept = np.arange(HYPOTHESES) % next(iter(ambiguity.mixtures.values()))[0].shape[2]
    points, mass = _coarse(fusion.posteriors['position'], SCORING_STEP['position'])
    truth = _systematic(mass, u)
    moves = np.asarray(moves, dtype=float)
    landing = points[truth][None, :] + moves[:, None]  # (C, S): the next tap's true position
    bins = ambiguity.position_bin(landing)
    # Beyond the map (the models' training range) a tap is taken to tell nothing.
    edges = ambiguity.position_edges
    known = ((landing >= edges[0]) & (landing <= edges[-1]))[:, :, None]
    total = np.zeros(len(moves))
    for name in quantities:
        if name not in ambiguity.mixtures:
            continue
        step = SCORING_STEP[name]
        if name == 'position':
            q_points, q_mass, q_truth = points, mass, truth
        else:
            q_points, q_mass = _coarse(fusion.posteriors[name], step)
            q_truth = _systematic(q_mass, u[(np.arange(HYPOTHESES) * 11) % HYPOTHESES])
        support = np.flatnonzero(q_mass >= q_mass.max() * SUPPORT)
        offset = support[None, :] - q_truth[:, None]  # (S, G) in steps
        table = ambiguity.log_likelihood(name)
        n_offsets = table.shape[-1]
        if ambiguity.periods[name] is None:
            offset = np.clip(offset + n_offsets // 2, 0, n_offsets - 1)
        else:
            offset = (offset + n_offsets // 2) % n_offsets
        # One flat look-up: row (level, bin, kept tap) per (move, truth), column the offset.
        rows = np.ravel_multi_index((level[None, :], bins, kept[None, :]), table.shape[:3])
        log_likelihood = table.reshape(-1).take(rows[:, :, None] * n_offsets + offset[None, :, :])
        log_post = np.log(q_mass[support]) + np.where(known, log_likelihood, 0.0)
        peak = log_post.max(axis=-1, keepdims=True)
        weights = np.exp(log_post - peak)
        norm = weights.sum(axis=-1)
        entropy = np.log(norm) + peak[..., 0] - (weights * log_post).sum(axis=-1) / norm
        total += entropy.mean(axis=1) + np.log(step)
    return total


def active_move(
    fusion: EpisodeFusion,
    ambiguity: AmbiguityMap,
    quantities,
    bounds: MoveBounds,
    last_dx: float,
    trusted_range_mm: float,
) -> tuple:
    """The trusted move across the ridge after which the posterior's expected entropy is
    lowest (``expected_entropies``; ties to the shorter travel). Yaw is kept."""
    candidates = trusted_moves(fusion, bounds, trusted_range_mm, ACTIVE_STEP_MM, ACTIVE_TRUST)
    costs = expected_entropies(fusion, ambiguity, quantities, candidates)
    costs = costs + TRAVEL_COST * np.abs(candidates - last_dx)
    dtheta = float(np.clip(0.0, bounds.dtheta_lo, bounds.dtheta_hi))
    return float(candidates[int(np.argmin(costs))]), dtheta


def flat_probability(taps: list, fusion: EpisodeFusion | None) -> float | None:
    """P(the surface is the flat stimulus): the curvature posterior's (without fusion, the
    latest tap's) mass above ``flat_lroc``; None without a curvature estimate."""
    if fusion is None:
        mixture = taps[-1].mixtures.get('curvature')
        return None if mixture is None else float(1.0 - mixture.cdf([flat_lroc()])[0])
    posterior = fusion.posteriors.get('curvature')
    if posterior is None or not posterior.n_taps:
        return None
    return float(posterior.probabilities()[posterior.points > flat_lroc()].sum())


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
        estimates, thresholds = fusion.estimates(full=False), settings.fused_thresholds
    n = len(taps)
    trust_text = ''
    trust = getattr(ambiguity, 'trust', None)
    if fusion is not None and trust is not None and settings.trust_risk < 1:
        thresholds, trust_text = trust.trusted_thresholds(
            thresholds, estimates, settings.trust_risk
        )

    def final(action: str, reason: str, names=None) -> Verdict:
        full = estimates if fusion is None else fusion.estimates()
        kept = {q: e for q, e in full.items() if names is None or q in names}
        return Verdict(action, kept, reason)

    if all(estimates[q].entropy <= thresholds[q] for q in quantities):
        text = _entropy_text(estimates, quantities, thresholds, 'all')
        trusted = f' ({trust_text})' if trust_text else ''
        return final('accept', f'accepted after {n} tap(s): {text}{trusted}')
    why = _entropy_text(estimates, quantities, thresholds, 'over')
    if trust_text:
        why = f'{why} ({trust_text})'
    flat = flat_probability(taps, fusion) if settings.flat_outcome else None
    if flat is not None and flat >= settings.flat_threshold:
        return final(
            'flat',
            f'flat: no ridge to localise after {n} tap(s), P(flat) {flat:.3f} >= '
            f'{settings.flat_threshold:.3f} ({why})',
            ('curvature',),
        )
    if n >= settings.max_taps:
        return final('give_up', f'gave up after {n} tap(s) (max_taps): {why}')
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
    'ACTIONS',
    'POLICIES',
    'PolicySettings',
    'MoveBounds',
    'TapRecord',
    'Verdict',
    'decide',
    'expected_entropies',
    'flat_probability',
    'tap_estimates',
    'fuse',
]

"""How far the models' confidence can be trusted, measured on taps they have not seen (ROS-free).

The models are surer of some taps than they are right about them: at the edge of their
training range, on the gentlest ridge, where a ridge's sides alias. ``TrustCalibration``
runs the trained models over held-out labelled taps (a fresh simulated set, another seed
than the training set's) and takes each tap's posterior as the fused policy sees it after
that one tap (``fusion.single_tap_summaries``: grid mode and entropy per quantity). Per
**region** (the curvature level and the 2.5 mm position bin the tap's own estimate falls
in: only what a decision knows) and per quantity it counts, at each entropy threshold of
``THRESHOLDS``, the taps at or below it and those of them that are wrong (more than 2 mm
or 10 deg off, ``episode_metrics.WRONG``, or any tap on the flat stimulus, which has
nothing to localise).

``caps(risk)`` turns the counts into, per region and quantity, the loosest threshold at
which the share of wrong taps stays at or below ``risk`` (each region's counts smoothed
towards its curvature level's, each level's towards all taps', ``PRIOR_TAPS`` each): the
fused and active policies accept only under the lower of their threshold and the cap of
the region their estimate is in (``trusted_thresholds``), so where held-out taps were
confidently wrong a first tap needs more taps fused with it. The cap holds for every
decision of the episode: taps near one place share the models' bias there, which
fusing them does not remove (the re-taps' move towards the crest, ``trusted_range_mm``,
is what leaves such a region). Saved inside the ambiguity map (``ambiguity_map
--held-out``); a map without it keeps the plain rule.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from mdn_perception.mixture import Mixture, difference

from .episode_metrics import WRONG
from .fusion import loop_period, on_episode_circle, single_tap_summaries

FORMAT = 'tactile-trust/1'
#: The entropy thresholds (nats) the counts are kept at: the caps' resolution.
THRESHOLDS = np.round(np.arange(-3.0, 6.0 + 1e-9, 0.125), 3)
#: Width (mm) and reach (+/- mm) of the position bins of a region.
POSITION_BIN_MM = 2.5
REACH_MM = 20.0
#: Smoothing: a region's rate counts as many taps of its level's rate, a level's of all taps'.
PRIOR_TAPS = 20.0
#: The quantities a localisation claims (the counts' keys).
CALIBRATED = tuple(WRONG)


@dataclass
class TrustCalibration:
    """Counts of held-out taps per (curvature level, position bin, threshold)."""

    lroc_levels: np.ndarray  # (C,)
    position_edges: np.ndarray  # (P + 1,) mm, of the tap's own position estimate
    accepted: dict  # quantity -> (C, P, T) taps with entropy <= THRESHOLDS[t]
    wrong: dict  # quantity -> (C, P, T) of them wrong
    _caps: dict = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def from_predictions(cls, lroc_levels, truth: dict, mixtures: dict) -> TrustCalibration:
        """``truth``: position (mm), orientation (deg) and flat (bool), arrays, one per tap;
        ``mixtures``: quantity -> Mixture, one row per tap, curvature included."""
        levels = np.asarray(lroc_levels, dtype=float)
        n_bins = int(round(2 * REACH_MM / POSITION_BIN_MM))
        edges = -REACH_MM + POSITION_BIN_MM * np.arange(n_bins + 1)
        summaries = {q: single_tap_summaries(q, m) for q, m in mixtures.items()}
        calibration = cls(levels, edges, {}, {})
        level, bin_ = calibration._region(summaries['curvature'][0], summaries['position'][0])
        flat = np.asarray(truth['flat'], dtype=bool)
        for name in CALIBRATED:
            modes, entropies = summaries[name]
            period = loop_period(name, mixtures[name].period)
            error = difference(modes, np.asarray(truth[name], dtype=float), period)
            is_wrong = flat | (np.abs(error) > WRONG[name])
            # The first threshold each tap's entropy is at or below: counted from there on.
            first = np.searchsorted(THRESHOLDS, entropies, side='left')
            shape = (len(levels), n_bins, len(THRESHOLDS) + 1)
            counts = np.zeros(shape)
            wrongs = np.zeros(shape)
            np.add.at(counts, (level, bin_, first), 1.0)
            np.add.at(wrongs, (level, bin_, first), is_wrong.astype(float))
            calibration.accepted[name] = np.cumsum(counts, axis=2)[..., :-1]
            calibration.wrong[name] = np.cumsum(wrongs, axis=2)[..., :-1]
        return calibration

    @classmethod
    def from_models(cls, models: dict, x, lroc_levels, truth: dict, chunk: int = 4096):
        """Run each model (``predict(x) -> Mixture``) over held-out taps; needs position,
        orientation and curvature models."""
        missing = [q for q in (*CALIBRATED, 'curvature') if q not in models]
        if missing:
            raise ValueError(f'the trust calibration needs a {", ".join(missing)} model')
        mixtures = {
            q: on_episode_circle(
                q,
                Mixture.concatenate(
                    models[q].predict(x[i : i + chunk]) for i in range(0, len(x), chunk)
                ),
                models[q].label_period,
            )
            for q in (*CALIBRATED, 'curvature')
        }
        return cls.from_predictions(lroc_levels, truth, mixtures)

    @property
    def n_taps(self) -> int:
        return int(self.accepted[CALIBRATED[0]][..., -1].sum())

    def _region(self, lroc, position_mm) -> tuple:
        lroc = np.asarray(lroc, dtype=float)
        level = np.argmin(np.abs(lroc[..., None] - self.lroc_levels), axis=-1)
        bin_ = np.digitize(position_mm, self.position_edges) - 1
        return level, np.clip(bin_, 0, len(self.position_edges) - 2)

    def rates(self, name: str) -> np.ndarray:
        """The smoothed share of wrong taps at or below each threshold: (C, P, T)."""
        n, w = self.accepted[name], self.wrong[name]
        n_level, w_level = n.sum(axis=1), w.sum(axis=1)
        n_all, w_all = n_level.sum(axis=0), w_level.sum(axis=0)
        overall = (w_all + 0.5) / (n_all + 1.0)  # an empty threshold: even odds
        level = (w_level + PRIOR_TAPS * overall) / (n_level + PRIOR_TAPS)
        return (w + PRIOR_TAPS * level[:, None, :]) / (n + PRIOR_TAPS)

    def caps(self, risk: float) -> dict:
        """quantity -> (C, P): the loosest threshold (nats) whose wrong share is <= ``risk``
        in each region; -inf where none is."""
        key = round(float(risk), 6)
        if key not in self._caps:
            caps = {}
            for name in CALIBRATED:
                ok = self.rates(name) <= risk
                last = len(THRESHOLDS) - 1 - np.argmax(ok[..., ::-1], axis=-1)
                caps[name] = np.where(ok.any(axis=-1), THRESHOLDS[last], -np.inf)
            self._caps[key] = caps
        return self._caps[key]

    def trusted_thresholds(self, thresholds: dict, estimates: dict, risk: float) -> tuple:
        """The thresholds a decision on ``estimates`` must meet: each calibrated quantity's
        lowered to the cap of the estimate's region. Returns (thresholds, a text naming
        the region)."""
        if 'curvature' not in estimates or 'position' not in estimates:
            return thresholds, ''
        level, bin_ = self._region(estimates['curvature'].mode, estimates['position'].mode)
        caps = self.caps(risk)
        capped = dict(thresholds)
        for name in CALIBRATED:
            if name in capped:
                capped[name] = min(capped[name], float(caps[name][level, bin_]))
        lo = self.position_edges[bin_]
        text = (
            f'region LROC {self.lroc_levels[level]:.2f}, position {lo:+.1f}..'
            f'{lo + POSITION_BIN_MM:+.1f} mm: thresholds capped at held-out wrong share '
            f'<= {risk:.1%}'
        )
        return capped, text

    # -- file (a section of the ambiguity map) ----------------------------------------------

    def to_json(self) -> dict:
        return {
            'format': FORMAT,
            'lroc_levels': self.lroc_levels.tolist(),
            'position_edges_mm': self.position_edges.tolist(),
            'thresholds_nats': THRESHOLDS.tolist(),
            'accepted': {q: v.astype(int).tolist() for q, v in self.accepted.items()},
            'wrong': {q: v.astype(int).tolist() for q, v in self.wrong.items()},
        }

    @classmethod
    def from_json(cls, data: dict) -> TrustCalibration:
        """ValueError when the section is not a readable calibration of this format."""
        if not isinstance(data, dict) or data.get('format') != FORMAT:
            raise ValueError(f'the trust section is not {FORMAT} (run ambiguity_map again)')
        if not np.allclose(data['thresholds_nats'], THRESHOLDS):
            raise ValueError('the trust section has other thresholds (run ambiguity_map again)')
        levels = np.asarray(data['lroc_levels'], dtype=float)
        edges = np.asarray(data['position_edges_mm'], dtype=float)
        shape = (len(levels), len(edges) - 1, len(THRESHOLDS))
        tables = {}
        for key in ('accepted', 'wrong'):
            tables[key] = {q: np.asarray(data[key][q], dtype=float) for q in CALIBRATED}
            for name, values in tables[key].items():
                if values.shape != shape or not np.all(values >= 0):
                    raise ValueError(f'the trust section: {key}.{name} is not {shape} counts')
        return cls(levels, edges, tables['accepted'], tables['wrong'])

"""How well a run of episodes went, against the simulation's ground truth (ROS-free).

Used by the ``episodes`` CLI (live graph) and ``benchmarks/policies.py`` (the
ROS-free loop), so both report the same figures: RMS error of the accepted
localised decisions on ridges per quantity (orientation wrap-aware, period
180 deg), taps per accepted decision and per episode, the give-up rate and the
tap rejection rate (taps that did not end an episode in acceptance, over all
taps); and the 'nothing to localise' calls: flat stimuli called flat (right),
ridges called flat (wrong), flat stimuli localised (wrong), the share of
accepted localisations that are wrong (> 2 mm or > 10 deg) and the share of
episodes that end in a correct answer (within 1 mm and 5 deg, or a flat
stimulus called flat).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from mdn_perception.data import FLAT_STIMULUS
from mdn_perception.mixture import difference

from .fusion import PERIODS, UNITS

#: A localisation is wrong beyond these errors, and correct within these (mm, deg).
WRONG = {'position': 2.0, 'orientation': 10.0}
CORRECT = {'position': 1.0, 'orientation': 5.0}


@dataclass(frozen=True)
class EpisodeResult:
    accepted: bool
    n_taps: int
    truth: dict  # quantity -> value (paper units); 'flat': whether the stimulus is flat
    estimate: dict  # quantity -> mode (paper units); may be empty on a give-up
    reason: str = ''
    #: 'localised', 'flat' or 'gave_up' (decision_core.OUTCOMES); by default from accepted.
    outcome: str | None = None

    @property
    def ended(self) -> str:
        """How the episode ended, given or taken from ``accepted``."""
        if self.outcome is not None:
            return self.outcome
        return 'localised' if self.accepted else 'gave_up'

    @property
    def on_flat(self) -> bool:
        return bool(self.truth.get('flat', False))

    def within(self, limits: dict) -> bool:
        """Whether every estimated quantity of ``limits`` is within its limit (wrap-aware)."""
        errors = [(self.error(q), limit) for q, limit in limits.items()]
        return all(e is None or abs(e) <= limit for e, limit in errors)

    def error(self, quantity: str) -> float | None:
        if quantity not in self.estimate or quantity not in self.truth:
            return None
        return float(difference(self.estimate[quantity], self.truth[quantity], PERIODS[quantity]))


def label_truth(label) -> dict:
    """A plate ``TapLabel`` as the quantities' true values (paper units)."""
    return {
        'position': label.position_mm,
        'orientation': label.orientation_deg,
        'curvature': label.lroc,
        'flat': label.stimulus == FLAT_STIMULUS,
    }


def summarise(results: list[EpisodeResult]) -> dict:
    """Figures of a run (units in the key names)."""
    n = len(results)
    accepted = [r for r in results if r.accepted]
    taps = sum(r.n_taps for r in results)
    summary = {
        'episodes': n,
        'accepted': len(accepted),
        'given_up': n - len(accepted),
        'give_up_rate': round((n - len(accepted)) / n, 4) if n else None,
        'taps': taps,
        'taps_per_episode': round(taps / n, 3) if n else None,
        'taps_per_decision': (
            round(sum(r.n_taps for r in accepted) / len(accepted), 3) if accepted else None
        ),
        'tap_rejection_rate': round((taps - len(accepted)) / taps, 4) if taps else None,
    }
    localised = [r for r in accepted if r.ended == 'localised']
    on_ridge = [r for r in localised if not r.on_flat]
    for quantity, unit in UNITS.items():
        errors = [e for r in on_ridge if (e := r.error(quantity)) is not None]
        key = f'{quantity}_rms_{unit.lower()}'
        summary[key] = round(float(np.sqrt(np.mean(np.square(errors)))), 3) if errors else None
    flat_episodes = [r for r in results if r.on_flat]
    ridge_episodes = [r for r in results if not r.on_flat]
    wrong = [r for r in localised if r.on_flat or not r.within(WRONG)]
    correct = [r for r in results if _correct(r)]

    def share(part, whole):
        return round(len(part) / len(whole), 4) if whole else None

    summary.update(
        {
            'localised': len(localised),
            'flat_calls': sum(r.ended == 'flat' for r in results),
            'flat_episodes': len(flat_episodes),
            'flat_called_correctly': share(
                [r for r in flat_episodes if r.ended == 'flat'], flat_episodes
            ),
            'ridges_called_flat': share(
                [r for r in ridge_episodes if r.ended == 'flat'], ridge_episodes
            ),
            'flat_localised': sum(r.ended == 'localised' for r in flat_episodes),
            'wrong_accepted': share(wrong, localised),
            'wrong_accepted_count': len(wrong),
            'correct_rate': share(correct, results),
        }
    )
    return summary


def _correct(result: EpisodeResult) -> bool:
    """A correct answer: a flat stimulus called flat, or a ridge localised within CORRECT."""
    if result.ended == 'flat':
        return result.on_flat
    return result.ended == 'localised' and not result.on_flat and result.within(CORRECT)


def summary_lines(summary: dict) -> list[str]:
    """Readable lines of ``summarise``'s figures."""

    def fmt(value, spec):
        return 'n/a' if value is None else format(value, spec)

    return [
        f"episodes {summary['episodes']}: accepted {summary['accepted']}, "
        f"gave up {summary['given_up']} (give-up rate {fmt(summary['give_up_rate'], '.1%')})",
        f"taps {summary['taps']}: {fmt(summary['taps_per_decision'], '.2f')} per accepted "
        f"decision, {fmt(summary['taps_per_episode'], '.2f')} per episode, "
        f"{fmt(summary['tap_rejection_rate'], '.1%')} of taps rejected",
        f"localised decisions' RMS error: position {fmt(summary['position_rms_mm'], '.2f')} mm,"
        f" orientation {fmt(summary['orientation_rms_deg'], '.2f')} deg (wrap-aware), "
        f"curvature {fmt(summary['curvature_rms_lroc'], '.3f')} LROC",
        f"flat calls {summary['flat_calls']}: {fmt(summary['flat_called_correctly'], '.1%')} of "
        f"the {summary['flat_episodes']} flat-stimulus episodes, "
        f"{fmt(summary['ridges_called_flat'], '.1%')} of the ridge episodes (wrong); "
        f"{summary['flat_localised']} flat-stimulus episode(s) localised (wrong)",
        f"wrong accepted (> 2 mm or > 10 deg, or on the flat stimulus): "
        f"{summary['wrong_accepted_count']} ({fmt(summary['wrong_accepted'], '.1%')} of "
        f"{summary['localised']} localised); correct answers (within 1 mm and 5 deg, or a flat "
        f"stimulus called flat): {fmt(summary['correct_rate'], '.1%')} of episodes",
    ]

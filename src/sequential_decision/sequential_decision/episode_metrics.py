"""How well a run of episodes went, against the simulation's ground truth (ROS-free).

Used by the ``episodes`` CLI (live graph) and ``benchmarks/policies.py`` (the
ROS-free loop), so both report the same figures: RMS error of the accepted
decisions per quantity (orientation wrap-aware, period 180 deg), taps per
accepted decision and per episode, the give-up rate and the tap rejection
rate (taps that did not end an episode in acceptance, over all taps).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from mdn_perception.mixture import difference

from .fusion import PERIODS, UNITS


@dataclass(frozen=True)
class EpisodeResult:
    accepted: bool
    n_taps: int
    truth: dict  # quantity -> value (paper units)
    estimate: dict  # quantity -> mode (paper units); may be empty on a give-up
    reason: str = ''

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
    for quantity, unit in UNITS.items():
        errors = [e for r in accepted if (e := r.error(quantity)) is not None]
        key = f'{quantity}_rms_{unit.lower()}'
        summary[key] = round(float(np.sqrt(np.mean(np.square(errors)))), 3) if errors else None
    return summary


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
        f"accepted decisions' RMS error: position {fmt(summary['position_rms_mm'], '.2f')} mm, "
        f"orientation {fmt(summary['orientation_rms_deg'], '.2f')} deg (wrap-aware), "
        f"curvature {fmt(summary['curvature_rms_lroc'], '.3f')} LROC",
    ]

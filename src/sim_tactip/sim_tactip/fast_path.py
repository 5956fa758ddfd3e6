"""The simulator's fast path at given taps, noise-free and with its own noise.

A tap seen through the simulated graph (rendered, detected, tracked, averaged) is compared with
the fast path (``TacTipSim.tap_batch``, what ``generate_dataset`` writes) at the same labels:
the RMS difference from the noise-free tap, against the baseline of a noisy fast-path tap at the
same labels (the marker and pose noise the simulator adds). Their ratio says how much the graph
adds to the simulator's own noise. Used by benchmarks/live_vs_sim.py and by tactile_tools
collect's test and benchmark.
"""

from __future__ import annotations

import math

import numpy as np

from .sim import MAX_DEPTH_MM, MAX_POSITION_MM, NoiseModel, TacTipSim


def rms_px(a, b) -> float:
    """RMS difference (px) of two displacement arrays; NaN values (lost markers) left out."""
    difference = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    return float(np.sqrt(np.nanmean(difference**2)))


def within_profile(position_mm: float, depth_mm: float) -> bool:
    """Whether the fast path can tap there (its profile spans +/-20 mm, the skin 0..8 mm)."""
    return abs(position_mm) <= MAX_POSITION_MM and 0.0 <= depth_mm <= MAX_DEPTH_MM


class FastPathReference:
    """Noise-free and noisy fast-path taps at given labels (one scene, two simulators)."""

    def __init__(self, scene=None, seed: int = 1):
        self.clean = TacTipSim(seed=0, scene=scene, noise=NoiseModel.none())
        self.noisy = TacTipSim(seed=seed, scene=scene)

    def taps(self, stimulus, position_mm, orientation_deg, depth_mm):
        """(noise-free, noisy) displacements, each (N, 2M) float32, of N taps given row by row
        (stimulus, position mm, orientation deg, depth mm below the crest; scalars broadcast)."""
        rows = np.broadcast_arrays(
            *(
                np.atleast_1d(np.asarray(v, dtype=np.float64))
                for v in (stimulus, position_mm, orientation_deg, depth_mm)
            )
        )
        pairs = [
            tuple(sim.tap_batch(int(k), [p], [o], d)[0][0] for sim in (self.clean, self.noisy))
            for k, p, o, d in zip(*rows, strict=True)
        ]
        width = 2 * self.clean.n_markers
        if not pairs:
            return np.empty((0, width), np.float32), np.empty((0, width), np.float32)
        truth, noisy = (np.stack(column) for column in zip(*pairs, strict=True))
        return truth, noisy

    def agreement(self, observed, stimulus, position_mm, orientation_deg, depth_mm) -> dict:
        """How far observed displacements (N, 2M) lie from the noise-free fast path at their
        labels, against the simulator's own noise: RMS px of both and their ratio."""
        truth, noisy = self.taps(stimulus, position_mm, orientation_deg, depth_mm)
        observed_px, baseline_px = rms_px(observed, truth), rms_px(noisy, truth)
        return {
            'taps': int(len(truth)),
            'observed_rms_px': round(observed_px, 3),
            'baseline_rms_px': round(baseline_px, 3),
            'ratio': round(observed_px / baseline_px, 3) if baseline_px > 0 else math.nan,
        }

    def close(self) -> None:
        self.clean.close()
        self.noisy.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self.close()
        return False


__all__ = ['FastPathReference', 'rms_px', 'within_profile']

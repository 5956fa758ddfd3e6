"""Where the loop's orientation floor (about 2 deg RMS at any taps per episode) comes from.

    .venv/bin/python benchmarks/orientation_floor.py [--models models] [--taps 300] [--seed 11]

On a fresh simulated set (its own seed) with the trained models, each measured on the same
taps:

1. the orientation model alone on single taps: RMS error (deg, wrap-aware) by stimulus and
   by offset from the crest, over all taps and over those the fused rule would accept
   (single-tap posterior entropy at or below ``--threshold``, nats);
2. single taps against four taps at the same pose fused (``policies.fuse``): if fusing
   independent taps of one pose hardly lowers the error, the error is shared by the taps of
   a pose (the models' bias there, or the labels), not the skin's noise;
3. the simulator's marker noise against the signal of a 1 deg turn: the RMS per marker
   coordinate of one tap's noise (two taps of one pose differenced, / sqrt 2) and of the
   noise-free displacement change from theta to theta + 1 deg, per stimulus at the crest
   and 10 mm off it (the simulator without noise: ``NoiseModel.none``), and what the noise
   alone allows one tap: noise / (1 deg change's length over all coordinates), deg.

Prints the tables, then one JSON line.
"""

import os

for _name in ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ[_name] = '1'

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
for _package in ('mdn_perception', 'sequential_decision', 'sim_tactip', 'tactile_common'):
    sys.path.insert(0, str(ROOT / 'src' / _package))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from mdn_perception.data import FLAT_STIMULUS  # noqa: E402
from mdn_perception.mixture import difference  # noqa: E402
from sequential_decision.ambiguity_cli import load_models  # noqa: E402
from sequential_decision.fusion import on_episode_circle, single_tap_summaries  # noqa: E402
from sequential_decision.policies import TapRecord, fuse  # noqa: E402
from sim_tactip.sim import NoiseModel, TacTipSim  # noqa: E402
from tactile_common.plate import N_STIMULI  # noqa: E402
from tqdm import tqdm  # noqa: E402

torch.set_num_threads(1)
REPEATS = 4  # taps per pose for the fused figure
OFFSET_BINS_MM = (0.0, 5.0, 10.0, 15.0)


def rms(values) -> float | None:
    values = np.asarray(values, dtype=float)
    return round(float(np.sqrt(np.mean(values**2))), 2) if len(values) else None


def model_errors(models, sim, taps: int, rng, threshold: float) -> dict:
    """Per stimulus: single-tap errors (all, accepted) by offset, and fused-4 vs single."""
    rows = {}
    for stimulus in tqdm(range(1, N_STIMULI + 1), desc='taps', unit='stimulus', leave=False):
        if stimulus == FLAT_STIMULUS:
            continue
        position = rng.uniform(-15.0, 15.0, taps)
        orientation = rng.uniform(-90.0, 90.0, taps)
        x, _ = sim.tap_batch(
            stimulus, np.repeat(position, REPEATS), np.repeat(orientation, REPEATS), 4.0
        )
        predicted = {
            q: on_episode_circle(q, m.predict(x), m.label_period) for q, m in models.items()
        }
        modes, entropies = single_tap_summaries('orientation', predicted['orientation'])
        truth = np.repeat(orientation, REPEATS)
        error = difference(modes, truth, predicted['orientation'].period)
        accepted = entropies <= threshold
        offset = np.abs(np.repeat(position, REPEATS))
        by_offset = {}
        for lo, hi in zip(OFFSET_BINS_MM, (*OFFSET_BINS_MM[1:], 15.01), strict=True):
            inside = (offset >= lo) & (offset < hi)
            by_offset[f'{lo:g}-{hi:g} mm'] = {
                'all': rms(error[inside]),
                'accepted': rms(error[inside & accepted]),
            }
        fused_errors = []
        for pose in range(taps):
            block = slice(pose * REPEATS, (pose + 1) * REPEATS)
            taps_of_pose = [
                TapRecord(k, 0.0, 0.0, {q: m[i] for q, m in predicted.items()})
                for k, i in enumerate(range(block.start, block.stop))
            ]
            estimate = fuse(taps_of_pose).estimates(full=False)['orientation']
            fused_errors.append(
                difference(estimate.mode, orientation[pose], predicted['orientation'].period)
            )
        rows[stimulus] = {
            'single_all_deg': rms(error),
            'single_accepted_deg': rms(error[accepted]),
            'accepted_share': round(float(accepted.mean()), 3),
            'fused_4_same_pose_deg': rms(fused_errors),
            'by_offset': by_offset,
        }
    return rows


def noise_against_signal(seed: int) -> dict:
    """Per stimulus at 0 and 10 mm: RMS per marker coordinate (px) of one tap's noise and of
    the noise-free change a 1 deg turn makes."""
    noisy = TacTipSim(seed=seed)
    clean = TacTipSim(seed=seed, noise=NoiseModel.none())
    rows = {}
    for stimulus in range(1, N_STIMULI + 1):
        if stimulus == FLAT_STIMULUS:
            continue
        for position in (0.0, 10.0):
            a, _ = noisy.tap_batch(stimulus, [position] * 50, [30.0] * 50, 4.0)
            b, _ = noisy.tap_batch(stimulus, [position] * 50, [30.0] * 50, 4.0)
            noise = float(np.sqrt(np.mean((a - b) ** 2) / 2.0))
            base, _ = clean.tap_batch(stimulus, [position], [30.0], 4.0)
            turned, _ = clean.tap_batch(stimulus, [position], [31.0], 4.0)
            signal = float(np.sqrt(np.mean((turned - base) ** 2)))
            rows[f'{stimulus}@{position:g}mm'] = {
                'noise_px': round(noise, 3),
                'one_degree_px': round(signal, 4),
                'noise_over_signal': round(noise / signal, 1) if signal > 0 else None,
                # What the noise alone allows one tap (a linear estimator's 1-sigma, deg): the
                # noise over the 1 deg change's length over all coordinates.
                'noise_limit_deg': round(noise / (signal * np.sqrt(base.size)), 2),
            }
    noisy.close()
    clean.close()
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--models', default=str(ROOT / 'models'))
    parser.add_argument('--taps', type=int, default=300, help='poses per stimulus')
    parser.add_argument('--seed', type=int, default=11)
    parser.add_argument(
        '--threshold', type=float, default=4.5, help="the fused rule's orientation threshold"
    )
    args = parser.parse_args(argv)
    models = load_models(args.models)
    sim = TacTipSim(seed=args.seed)
    errors = model_errors(models, sim, args.taps, np.random.default_rng(args.seed), args.threshold)
    sim.close()
    noise = noise_against_signal(args.seed + 1)
    print(
        f'== orientation RMS error (deg) on single taps and 4 taps of one pose fused '
        f'(accepted: single-tap entropy <= {args.threshold} nats)'
    )
    for stimulus, row in errors.items():
        offsets = ', '.join(
            f"{k}: {v['all']}/{v['accepted']}" for k, v in row['by_offset'].items()
        )
        print(
            f"  stimulus {stimulus}: single {row['single_all_deg']}, accepted "
            f"{row['single_accepted_deg']} ({row['accepted_share']:.0%}), fused 4 "
            f"{row['fused_4_same_pose_deg']}; by offset all/accepted: {offsets}"
        )
    print('== marker noise of one tap against the change a 1 deg turn makes (px per coordinate)')
    for key, row in noise.items():
        print(
            f"  stimulus {key}: noise {row['noise_px']}, 1 deg {row['one_degree_px']} "
            f"(noise / signal {row['noise_over_signal']}; the noise alone limits one tap to "
            f"{row['noise_limit_deg']} deg)"
        )
    print(json.dumps({'errors': errors, 'noise_vs_one_degree': noise}))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

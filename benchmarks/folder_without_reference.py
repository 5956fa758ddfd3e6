"""A lab's folder with no no-contact frame: the reference from the taps against the true one.

The simulator (sim_tactip) renders a training and a held-out folder like a lab's:
one PNG per tap, every frame a tap (stimulus 5, a 10 mm ridge; depth 3-5 mm,
position +-12 mm, orientation +-45 deg) and a targets.csv with pose_1..pose_6
(pose_2 position, pose_3 depth, pose_6 orientation). The true no-contact frame
is written outside the folders. Each folder is converted by images_to_dataset

- with the true reference (``--reference rest.png``),
- with no configuration (no ``--reference``, ``--detector``: the reference is
  built from the taps), the held-out folder either on its own (its own taps'
  reference) or sharing the training set's (``--reference train.h5``),

and a small MDN per quantity (``mdn_perception`` train: 64 units, few epochs, fixed L2,
learning rate and patience, so no built-in search) is trained, with 3 seeds, on
each training set and scored (``evaluate``) on the matching held-out set.
Goal: MAE from the taps within 10 % of the MAE with the true reference.

    .venv/bin/python benchmarks/folder_without_reference.py [--train 1500 --test 400]
    .venv/bin/python benchmarks/folder_without_reference.py --write-folders lab   # folders only
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import json
import os
import sys
import tempfile
import time

import cv2
import numpy as np
from sim_tactip.sim import NoiseModel, TacTipSim
from tactile_common.dataset import load_dataset
from tqdm import tqdm

from marker_tracker import images_to_dataset
from mdn_perception import evaluate_cli, train_cli

STIMULUS = 5
POSITION_MM = 12.0
ORIENTATION_DEG = 45.0
DEPTH_MM = (3.0, 5.0)
QUANTITIES = ('position', 'orientation')


def write_folder(sim, root, taps, rng, desc):
    """``taps`` rendered tap frames and a targets.csv in ``root``; the true displacements."""
    os.makedirs(root)
    rest = sim.reference_positions()
    truth = []
    with open(os.path.join(root, 'targets.csv'), 'w', newline='') as handle:
        table = csv.writer(handle)
        table.writerow(['image_name', *[f'pose_{k}' for k in range(1, 7)]])
        for i in tqdm(range(taps), desc=desc, unit='tap', leave=False):
            position = rng.uniform(-POSITION_MM, POSITION_MM)
            orientation = rng.uniform(-ORIENTATION_DEG, ORIENTATION_DEG)
            depth = rng.uniform(*DEPTH_MM)
            displacement, _ = sim.tap_batch(STIMULUS, [position], [orientation], depth)
            truth.append(displacement.reshape(-1, 2))
            name = f'tap_{i:05d}.png'
            cv2.imwrite(os.path.join(root, name), sim.render(rest + truth[-1]))
            table.writerow([name, 0.0, f'{position:.4f}', f'{depth:.4f}', 0.0, 0.0,
                            f'{orientation:.4f}'])  # fmt: skip
    return np.array(truth)


def convert(folder, out, *extra):
    """images_to_dataset on ``folder`` (quiet); its report and the seconds it took."""
    start = time.perf_counter()
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = images_to_dataset.main(
            [
                '--images', folder, '--labels', os.path.join(folder, 'targets.csv'),
                '--map', 'position_mm=pose_2', '--map', 'orientation_deg=pose_6',
                '--out', out, '--quiet', *extra,
            ]
        )  # fmt: skip
    if code != 0:
        raise SystemExit(f'images_to_dataset failed on {folder}:\n{printed.getvalue()}')
    seconds = time.perf_counter() - start
    with open(f'{out}.report.json') as handle:
        return json.load(handle), seconds, printed.getvalue()


def train(data, out, quantity, args, seed):
    with contextlib.redirect_stdout(io.StringIO()):
        code = train_cli.main(
            ['--data', data, '--quantity', quantity, '--out', out, '--epochs', str(args.epochs),
             '--patience', str(args.epochs), '--units', str(args.units), '--l2', str(args.l2),
             '--lr', '1e-3', '--seed', str(seed), '--quiet']
        )  # fmt: skip
    if code != 0:
        raise SystemExit(f'train failed on {data} ({quantity})')


def mae(models, data):
    results = evaluate_cli.evaluate(models, data, progress=False)
    return {q: results[q]['mae_mode'] for q in QUANTITIES}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--train', type=int, default=1500, help='training taps (1500)')
    parser.add_argument('--test', type=int, default=400, help='held-out taps (400)')
    parser.add_argument('--epochs', type=int, default=100, help='MDN epochs (100)')
    parser.add_argument('--units', type=int, default=64, help='MDN units per layer (64)')
    parser.add_argument('--seeds', type=int, default=3, help='training seeds per set (3)')
    parser.add_argument('--l2', type=float, default=0.1, help='MDN L2 (0.1; fixed, no search)')
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument(
        '--write-folders',
        metavar='DIR',
        help='only write the simulated folders (DIR/train, DIR/test, DIR/rest.png) and stop',
    )
    args = parser.parse_args()
    if args.write_folders:
        return measure(args, args.write_folders)
    with tempfile.TemporaryDirectory(prefix='folder_without_reference_') as work:
        return measure(args, work)


def measure(args, work: str) -> int:
    """Write the folders in ``work``; unless --write-folders, convert, train and score."""
    os.makedirs(work, exist_ok=True)
    path = lambda *parts: os.path.join(work, *parts)  # noqa: E731
    rng = np.random.default_rng(args.seed)
    with TacTipSim(seed=args.seed, noise=NoiseModel(frames=1)) as sim:
        rest = sim.reference_positions()
        cv2.imwrite(path('rest.png'), sim.render(rest))
        truth_train = write_folder(sim, path('train'), args.train, rng, 'train folder')
        write_folder(sim, path('test'), args.test, rng, 'test folder')
    if args.write_folders:
        print(f'wrote {path("train")} ({args.train} taps), {path("test")} ({args.test}) and the '
              f'true no-contact frame {path("rest.png")}')  # fmt: skip
        return 0

    runs = {
        'true reference': ('true_train.h5', 'true_test.h5', ['--reference', path('rest.png')]),
        'taps, test on its own': ('taps_train.h5', 'taps_test_own.h5', []),
        'taps, test shares train': ('taps_train.h5', 'taps_test_shared.h5', None),
    }
    figures = {'train_taps': args.train, 'test_taps': args.test, 'epochs': args.epochs}
    conversions = {}
    for train_set, test_set, extra in tqdm(runs.values(), desc='convert', leave=False):
        if train_set not in conversions:
            conversions[train_set] = convert(path('train'), path(train_set), *(extra or []))
        if extra is None:
            extra = ['--reference', path(train_set)]
        conversions[test_set] = convert(path('test'), path(test_set), *extra)

    taps_report = conversions['taps_train.h5'][0]
    print(conversions['taps_train.h5'][2].split('wrote')[0].rstrip())
    reference = np.array(load_dataset(path('taps_train.h5')).params['reference_positions'])
    offset = reference - rest
    median_truth = np.median(truth_train, axis=0)
    figures['reference_from_taps'] = {
        'source': taps_report['decisions']['reference']['source'],
        'taps_used': taps_report['decisions']['reference']['taps_used'],
        'offset_from_rest_px_mean': float(np.hypot(*offset.T).mean()),
        'offset_from_rest_px_max': float(np.hypot(*offset.T).max()),
        'offset_minus_median_tap_displacement_px_mean': float(
            np.hypot(*(offset - median_truth).T).mean()
        ),
    }
    for set_name, (report, seconds, _) in conversions.items():
        figures[set_name] = {
            'written': report['taps_written'],
            'rows': report['rows'],
            'taps_with_filled_markers': report['markers_filled']['taps'],
            'seconds': round(seconds, 1),
        }

    # Training noise: the sets' inputs differ by a fixed offset per element, which the MDN's
    # standardisation removes, but a tiny input change still moves a short training run; each
    # set is trained with several seeds and the mean MAE compared, the spread shown.
    scores, spread, trained = {}, {}, {}
    with tqdm(total=2 * len(QUANTITIES) * args.seeds, desc='train', leave=False) as bar:
        for train_set in dict.fromkeys(t for t, _, _ in runs.values()):
            trained[train_set] = []
            for seed in range(args.seeds):
                models = [path(f'{train_set}.{q}.{seed}.pt') for q in QUANTITIES]
                for q, model in zip(QUANTITIES, models, strict=True):
                    train(path(train_set), model, q, args, seed)
                    bar.update()
                trained[train_set].append(models)
    for name, (train_set, test_set, _) in runs.items():
        per_seed = [mae(models, path(test_set)) for models in trained[train_set]]
        scores[name] = {q: float(np.mean([m[q] for m in per_seed])) for q in QUANTITIES}
        spread[name] = {q: [min(m[q] for m in per_seed), max(m[q] for m in per_seed)]
                        for q in QUANTITIES}  # fmt: skip
    base = scores['true reference']
    print(f'\nfolder without a no-contact frame: {args.train} training taps, {args.test} '
          f'held-out, stimulus {STIMULUS}, depth {DEPTH_MM[0]:g}-{DEPTH_MM[1]:g} mm; MDN '
          f'{args.units} units, {args.epochs} epochs, mean of {args.seeds} seeds')  # fmt: skip
    ref = figures['reference_from_taps']
    print(
        f'reference from {ref["taps_used"]} taps: {ref["offset_from_rest_px_mean"]:.2f} px from '
        f'the true rest on average (max {ref["offset_from_rest_px_max"]:.2f}); minus the median '
        f'tap displacement {ref["offset_minus_median_tap_displacement_px_mean"]:.2f} px'
    )
    print(f'{"reference":<24} {"position MAE (mm) [seeds]":>28} {"ratio":>6} '
          f'{"orientation MAE (deg) [seeds]":>31} {"ratio":>6}')  # fmt: skip
    for name, s in scores.items():
        ratios = {q: s[q] / base[q] for q in QUANTITIES}
        figures[name] = {**{f'{q}_mae': s[q] for q in QUANTITIES},
                         **{f'{q}_mae_seeds': spread[name][q] for q in QUANTITIES},
                         **{f'{q}_ratio': ratios[q] for q in QUANTITIES}}  # fmt: skip
        low_p, high_p = spread[name]['position']
        low_o, high_o = spread[name]['orientation']
        print(f'{name:<24} {s["position"]:>10.3f} [{low_p:.3f}-{high_p:.3f}] '
              f'{ratios["position"]:>9.2f} {s["orientation"]:>12.2f} [{low_o:.2f}-{high_o:.2f}] '
              f'{ratios["orientation"]:>9.2f}')  # fmt: skip
    shared = figures['taps, test shares train']
    figures['goal_met'] = bool(max(shared['position_ratio'], shared['orientation_ratio']) <= 1.1)
    print(f'goal (taps within 10 % of the true reference, test sharing the training set\'s '
          f'reference): {"met" if figures["goal_met"] else "not met"}')  # fmt: skip
    print(json.dumps(figures))
    return 0


if __name__ == '__main__':
    sys.exit(main())

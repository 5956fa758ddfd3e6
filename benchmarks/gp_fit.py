"""Sparse GP (Subset of Regressors): fit time and accuracy on the simulated data sets.

Trains ``mdn_perception.gp`` on 9 stimuli x 1000 simulated taps (``generate_dataset --seed
1``) and tests on another 9000 (``--seed 2``), as the issue's goals. Two tables:

1. The inducing-point count (active-set size) m: fit time and position RMS for m = 500 ...
   3000, each as a ratio to the default (gp.DEFAULT_INDUCING_POINTS), the measurement the
   default was chosen by.
2. Each quantity at the default m, one fixed kernel and length scale (no optimisation):
   fit time, batch prediction rate, RMS on the aliasing test set and, trained on aliasing
   data, on the no-aliasing test set; the last as a ratio to the issue's untuned NN probe.

Usage: .venv/bin/python benchmarks/gp_fit.py [--train T.h5 --test T.h5] [--quick]
(without data sets it generates them into a temporary folder). Last line: one JSON object.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for package in ('mdn_perception', 'tactile_common', 'sim_tactip'):
    sys.path.insert(0, str(ROOT / 'src' / package))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from mdn_perception.data import no_aliasing_mask, quantity  # noqa: E402
from mdn_perception.gp import DEFAULT_INDUCING_POINTS, GPConfig, train_gp  # noqa: E402
from tactile_common.dataset import load_dataset  # noqa: E402

#: The issue's untuned NN probe, trained on aliasing data, tested on no-aliasing data.
NN_PROBE = {'position': 1.81, 'orientation': 20.7, 'curvature': 0.089}
KERNEL, LENGTHSCALE = 'exponential', 20.0


def datasets(args, scratch: Path) -> tuple[str, str]:
    if args.train and args.test:
        return args.train, args.test
    from sim_tactip.generate_dataset import main as generate

    paths = []
    for name, seed in (('train', 1), ('test', 2)):
        path = scratch / f'{name}.h5'
        generate(
            ['--stimuli', '1-9', '--taps-per-stimulus', '1000', '--seed', str(seed)]
            + ['--out', str(path), '--quiet']
        )
        paths.append(str(path))
    return paths[0], paths[1]


def rms(error) -> float:
    return float(np.sqrt(np.mean(np.square(error))))


def evaluate(train, test, name: str, m: int) -> dict:
    column = quantity(name).column
    config = GPConfig(kernel=KERNEL, lengthscale=LENGTHSCALE, inducing_points=m)
    cpu = time.process_time()
    model, history = train_gp(config, train.displacement, getattr(train, column), name, False)
    cpu = time.process_time() - cpu
    start = time.perf_counter()
    mixture = model.predict(test.displacement)
    predict_s = time.perf_counter() - start
    error = mixture.mean() - getattr(test, column)
    clean = no_aliasing_mask(test, name)
    return {
        'fit_s': round(history['seconds'], 2),
        'fit_cpu_s': round(cpu, 2),
        'predict_taps_per_s': round(len(error) / predict_s, 1),
        'rms_aliasing_test': round(rms(error), 4),
        'rms_no_aliasing_test': round(rms(error[clean]), 4),
        'mean_std': round(float(mixture.std().mean()), 4),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--train', help='training data set (default: generate, seed 1)')
    parser.add_argument('--test', help='test data set (default: generate, seed 2)')
    parser.add_argument('--quick', action='store_true', help='m sweep 500, 1000 only')
    args = parser.parse_args(argv)
    figures = {'threads': torch.get_num_threads(), 'kernel': KERNEL, 'lengthscale': LENGTHSCALE}
    with tempfile.TemporaryDirectory() as scratch:
        train_path, test_path = datasets(args, Path(scratch))
        train, test = load_dataset(train_path), load_dataset(test_path)
    figures['train_taps'], figures['test_taps'] = len(train), len(test)

    sweep = (500, 1000) if args.quick else (500, 1000, 2000, 3000)
    default = evaluate(train, test, 'position', DEFAULT_INDUCING_POINTS)
    print(f'inducing points (position, {len(train)} training taps, {figures["threads"]} threads)')
    print('    m | fit s | CPU s | x default | RMS aliasing mm | RMS no-aliasing mm | x default')
    for m in sweep:
        row = default if m == DEFAULT_INDUCING_POINTS else evaluate(train, test, 'position', m)
        figures[f'position_m{m}'] = row
        print(
            f'{m:5d} | {row["fit_s"]:5.1f} | {row["fit_cpu_s"]:5.1f} | '
            f'{row["fit_cpu_s"] / default["fit_cpu_s"]:9.2f} | '
            f'{row["rms_aliasing_test"]:15.3f} | {row["rms_no_aliasing_test"]:18.3f} | '
            f'{row["rms_no_aliasing_test"] / default["rms_no_aliasing_test"]:9.3f}'
        )

    print(f'\nper quantity, m = {DEFAULT_INDUCING_POINTS}, {KERNEL} kernel, length {LENGTHSCALE}')
    print('quantity    | fit s | CPU s | taps/s | RMS aliasing | RMS no-aliasing | x NN probe')
    for name in ('position', 'orientation', 'curvature'):
        row = (
            default if name == 'position' else evaluate(train, test, name, DEFAULT_INDUCING_POINTS)
        )
        ratio = row['rms_no_aliasing_test'] / NN_PROBE[name]
        row['no_aliasing_vs_nn_probe'] = round(ratio, 3)
        figures[name] = row
        unit = quantity(name).unit
        print(
            f'{name:11s} | {row["fit_s"]:5.1f} | {row["fit_cpu_s"]:5.1f} | '
            f'{row["predict_taps_per_s"]:6.0f} | '
            f'{row["rms_aliasing_test"]:8.3f} {unit:4s}| {row["rms_no_aliasing_test"]:11.3f} '
            f'{unit:4s}| {ratio:10.2f}'
        )
    print(json.dumps(figures))
    return 0


if __name__ == '__main__':
    sys.exit(main())

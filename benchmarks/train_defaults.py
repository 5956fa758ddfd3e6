"""train's defaults on data unlike the simulator's, and on the simulator's own (issue 22.3).

1. A set unlike the simulator's: ``generate_dataset`` with another marker pitch (2.6 mm, not
   3 mm) and label ranges (+/-12 mm, +/-45 deg, not +/-20 mm, +/-90 deg), then its
   displacements scaled by 0.6 and given 0.5 px more noise (a stiffer, noisier skin), at the
   real set's size (9 x 420 taps to train, 9 x 130 to test). ``train`` with no options (the
   built-in search) against the best of a small grid (L2 1, 0.1, 0.01 x patience 30, 60
   epochs, lr 1e-3) scored on the test set: MAE of the mode, ratio default / best.
2. The simulated set (9 x 1000 taps, +/-20 mm, as the demo's; test 9 x 200, another seed):
   ``train`` with today's fixed defaults (``--no-search``: L2 1.0, patience 30, lr 1e-3)
   before, and with no options after, same split: MAE ratio after / before.

Usage: .venv/bin/python benchmarks/train_defaults.py [--scale 1.0] [--quantities position,...]
(``--scale`` multiplies every set's size: develop at 0.2). Last line: one JSON object.
"""

from __future__ import annotations

import argparse
import contextlib
import io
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
import yaml  # noqa: E402
from mdn_perception.data import load_labelled  # noqa: E402
from mdn_perception.model_file import load_model, save_model  # noqa: E402
from mdn_perception.training import TrainConfig, train_model  # noqa: E402
from tactile_common.dataset import DatasetWriter, load_dataset  # noqa: E402
from tactile_common.plate import default_scene_path  # noqa: E402
from tqdm import tqdm  # noqa: E402

from mdn_perception import evaluate_cli, train_cli  # noqa: E402
from sim_tactip import generate_dataset  # noqa: E402

GRID = [(l2, patience) for l2 in (1.0, 0.1, 0.01) for patience in (30, 60)]
#: The unlike set: marker pitch (m), label ranges, displacement scale and extra noise (px).
UNLIKE_PITCH_M, UNLIKE_RANGE_MM, UNLIKE_RANGE_DEG = 0.0026, 12.0, 45.0
UNLIKE_SCALE, UNLIKE_NOISE_PX = 0.6, 0.5


def generate(out: Path, taps: int, seed: int, extra: list[str]) -> Path:
    argv = ['--stimuli', '1-9', '--taps-per-stimulus', str(taps), '--seed', str(seed)]
    with contextlib.redirect_stdout(io.StringIO()):
        code = generate_dataset.main([*argv, '--quiet', '--out', str(out), *extra])
    if code != 0:
        raise SystemExit(f'generate_dataset failed for {out}')
    return out


def unlike_scene(folder: Path) -> Path:
    scene = yaml.safe_load(default_scene_path().read_text())
    scene['sensor']['marker_pitch'] = UNLIKE_PITCH_M
    path = folder / 'unlike_scene.yaml'
    path.write_text(yaml.safe_dump(scene))
    return path


def transformed(source: Path, out: Path, seed: int) -> Path:
    """``source`` with its displacements scaled by UNLIKE_SCALE plus UNLIKE_NOISE_PX noise."""
    data = load_dataset(source)
    rng = np.random.default_rng(seed)
    x = data.displacement * UNLIKE_SCALE
    x = x + rng.normal(scale=UNLIKE_NOISE_PX, size=x.shape)
    with DatasetWriter(out, n_markers=data.n_markers, attrs={'source': 'sim'}) as writer:
        labels = (data.position_mm, data.orientation_deg, data.lroc, data.stimulus, data.contact)
        writer.append(x.astype(np.float32), *labels)
        writer.finish()
    return out


def mae(model_path: Path, test: Path, quantity: str) -> float:
    scores = evaluate_cli.evaluate([model_path], test, progress=False)[quantity]
    return float(scores.get('mae_mode_wrap', scores['mae_mode']))


def train_default(data: Path, out: Path, quantity: str, extra=()) -> tuple[Path, float]:
    """``train`` from the command line with no hyperparameter options (or ``extra``)."""
    started = time.perf_counter()
    argv = ['--data', str(data), '--quantity', quantity, '--out', str(out), '--quiet', *extra]
    with contextlib.redirect_stdout(io.StringIO()) as printed:
        code = train_cli.main(argv)
    if code != 0:
        raise SystemExit(f'train failed on {data} ({quantity}): {printed.getvalue()}')
    return out, time.perf_counter() - started


def grid(data: Path, test: Path, quantity: str, folder: Path, bar) -> list[dict]:
    """Every GRID setting trained on ``data`` and scored on ``test`` (the oracle)."""
    x, y, period = load_labelled(data, quantity)
    rows = []
    for l2, patience in GRID:
        started = time.perf_counter()
        config = TrainConfig(l2=l2, patience=patience)
        model, history = train_model(config, x, y, quantity, False, period)
        path = save_model(model, folder / f'{quantity}-grid-{l2:g}-{patience}.pt')
        rows.append(
            dict(
                l2=l2,
                patience=patience,
                mae=mae(Path(path), test, quantity),
                epochs=history['epochs_run'],
                seconds=time.perf_counter() - started,
            )
        )
        bar.update(1)
    return rows


def sim_part(results, quantity, folder, sim_train, sim_test, bar) -> None:
    """Part 2: the simulated set, today's fixed defaults (before) and the search (after)."""
    before, before_s = train_default(
        sim_train, folder / f'{quantity}-before.pt', quantity, ['--no-search']
    )
    bar.update(1)
    after, after_s = train_default(sim_train, folder / f'{quantity}-after.pt', quantity)
    bar.update(1)
    row = {
        'before_mae': mae(before, sim_test, quantity),
        'after_mae': mae(after, sim_test, quantity),
        'before_seconds': before_s,
        'after_seconds': after_s,
        'after_chosen': load_model(after).hyperparameter_search['chosen'],
    }
    row['ratio_after_to_before'] = row['after_mae'] / row['before_mae']
    results['sim'][quantity] = row
    print(json.dumps({'sim': {quantity: row}}), file=sys.stderr)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--scale', type=float, default=1.0, help='set sizes x this (default 1)')
    parser.add_argument('--quantities', default='position,orientation')
    parser.add_argument('--skip-sim', action='store_true', help='part 1 only')
    parser.add_argument('--skip-unlike', action='store_true', help='part 2 only')
    args = parser.parse_args()
    torch.set_num_threads(1)
    quantities = args.quantities.split(',')
    size = lambda taps: max(8, int(round(taps * args.scale)))  # noqa: E731
    results = {'unlike': {}, 'sim': {}, 'scale': args.scale}
    part1 = 0 if args.skip_unlike else len(GRID) + 1
    steps = len(quantities) * (part1 + (0 if args.skip_sim else 2))
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        scene = unlike_scene(folder)
        unlike = ['--scene', str(scene), '--position-range-mm', str(UNLIKE_RANGE_MM)]
        unlike += ['--orientation-range-deg', str(UNLIKE_RANGE_DEG)]
        print('generating the data sets ...', file=sys.stderr)
        sim_train = sim_test = None
        if not args.skip_unlike:
            raw_train = generate(folder / 'unlike_raw_train.h5', size(420), 11, unlike)
            raw_test = generate(folder / 'unlike_raw_test.h5', size(130), 12, unlike)
            train = transformed(raw_train, folder / 'unlike_train.h5', 13)
            test = transformed(raw_test, folder / 'unlike_test.h5', 14)
        if not args.skip_sim:
            sim = ['--position-range-mm', '20']
            sim_train = generate(folder / 'sim_train.h5', size(1000), 1, sim)
            sim_test = generate(folder / 'sim_test.h5', size(200), 2, sim)
        bar = tqdm(total=steps, desc='trainings', unit='model', file=sys.stderr)
        for quantity in quantities:
            if args.skip_unlike:
                sim_part(results, quantity, folder, sim_train, sim_test, bar)
                continue
            tried = grid(train, test, quantity, folder, bar)
            best = min(tried, key=lambda row: row['mae'])
            model, seconds = train_default(train, folder / f'{quantity}-default.pt', quantity)
            bar.update(1)
            chosen = load_model(model).hyperparameter_search['chosen']
            default = mae(model, test, quantity)
            results['unlike'][quantity] = {
                'grid': tried,
                'best': best,
                'default_mae': default,
                'default_seconds': seconds,
                'default_chosen': chosen,
                'ratio_default_to_best': default / best['mae'],
            }
            print(json.dumps({'unlike': {quantity: results['unlike'][quantity]}}), file=sys.stderr)
            if not args.skip_sim:
                sim_part(results, quantity, folder, sim_train, sim_test, bar)
        bar.close()
        results['sizes'] = {}
        if not args.skip_unlike:
            results['sizes'].update(
                unlike_train=len(load_dataset(train)), unlike_test=len(load_dataset(test))
            )
        if not args.skip_sim:
            results['sizes'].update(
                sim_train=len(load_dataset(sim_train)), sim_test=len(load_dataset(sim_test))
            )
    report(results)
    print(json.dumps(results))
    return 0


def report(results: dict) -> None:
    units = {'position': 'mm', 'orientation': 'deg', 'curvature': 'LROC'}
    print(f'sizes: {results["sizes"]}')
    print('1. unlike the simulator: MAE of the mode on the test set')
    for quantity, r in results['unlike'].items():
        unit = units[quantity]
        for row in r['grid']:
            print(
                f'   {quantity} grid L2 {row["l2"]:g} patience {row["patience"]}: '
                f'{row["mae"]:.4f} {unit} ({row["epochs"]} epochs, {row["seconds"]:.0f} s)'
            )
        chosen = ', '.join(f'{k} {v:g}' for k, v in r['default_chosen'].items())
        print(
            f'   {quantity} default (search chose {chosen}): {r["default_mae"]:.4f} {unit} '
            f'in {r["default_seconds"]:.0f} s; best grid {r["best"]["mae"]:.4f}; '
            f'ratio {r["ratio_default_to_best"]:.3f} (goal <= 1.05)'
        )
    if results['sim']:
        print('2. the simulated set: today\'s fixed defaults (before) and the search (after)')
    for quantity, r in results['sim'].items():
        unit = units[quantity]
        chosen = ', '.join(f'{k} {v:g}' for k, v in r['after_chosen'].items())
        print(
            f'   {quantity}: before {r["before_mae"]:.4f} {unit} ({r["before_seconds"]:.0f} s), '
            f'after {r["after_mae"]:.4f} {unit} ({r["after_seconds"]:.0f} s, chose {chosen}); '
            f'ratio {r["ratio_after_to_before"]:.3f} (goal <= 1)'
        )


if __name__ == '__main__':
    sys.exit(main())

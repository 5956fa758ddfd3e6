"""Lost markers: train on every tap, lost markers filled by the one rule, or drop those taps?

Simulated tap data sets (sim_tactip ``generate_dataset``: 9 stimuli x 300 taps to train,
seed 1; 9 x 150 to test, seed 2) lose pins as a real TacTip's do: in a share of the taps,
1 to K random pins, more often near the rim (weight 0.15 + (r / r_max)^4). Two cases:
'light' (15 % of taps lose 1-10 pins, as 573 of 3762 taps of a real 127-pin set) and
'heavy' (68 % lose 1-18, as the flat-surface set whose every frame kept at least 109).
The lost values are filled by ``tactile_common.lost_markers.fill_lost``, the rule the
tracker and the converters apply, in train and test sets alike. Per case, an MDN of
position (small, fast configuration, the same for all) is trained

  (a) on the whole filled training set (no tap dropped), and
  (b) on its all-matched taps only (what the old default --min-matched did),

and both are tested on the same filled test set: MAE and RMS of the mode, overall, on the
test taps with filled markers and on the no-aliasing test taps, each the mean over
``--seeds`` training seeds, and the ratio a / b (below 1: filling is better). A model
trained and tested on the clean sets gives the figure with nothing lost. Also: how far the
filled values lie from the simulator's truth, for the rule and for the plain mean of the
six nearest measured neighbours (the tracker's search prediction).

Usage: .venv/bin/python benchmarks/lost_markers.py [--taps 300 --test-taps 150] [--quick]
Last line: one JSON object. A few minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), '..'))
for _pkg in ('tactile_common', 'sim_tactip', 'mdn_perception'):
    sys.path.insert(0, os.path.join(ROOT, 'src', _pkg))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from mdn_perception.data import no_aliasing_mask  # noqa: E402
from mdn_perception.training import TrainConfig, train_model  # noqa: E402
from sim_tactip.generate_dataset import main as generate  # noqa: E402
from sim_tactip.sim import TacTipSim  # noqa: E402
from tactile_common.dataset import load_dataset  # noqa: E402
from tactile_common.lost_markers import (  # noqa: E402
    Neighbourhood,
    fill_lost,
    neighbour_mean,
    neighbour_table,
)
from tqdm import tqdm  # noqa: E402

#: (share of taps that lose pins, most pins one tap loses)
CASES = {'light': (0.15, 10), 'heavy': (0.68, 18)}
CONFIG = dict(kind='mdn', hidden_layers=2, units=128, components=3, epochs=300, patience=20)


def knock_out(n_taps, reference, share, most, rng) -> np.ndarray:
    """(n_taps, n) lost masks: ``share`` of the taps lose 1..``most`` pins, rim-weighted."""
    radius = np.hypot(*(reference - reference.mean(axis=0)).T)
    weight = 0.15 + (radius / radius.max()) ** 4
    weight /= weight.sum()
    lost = np.zeros((n_taps, len(reference)), bool)
    for tap in np.flatnonzero(rng.random(n_taps) < share):
        lost[tap, rng.choice(len(reference), rng.integers(1, most + 1), False, weight)] = True
    return lost


def fill_all(x, lost, around) -> np.ndarray:
    """Every tap's lost values replaced by the one rule (they are NaN first: nothing leaks)."""
    holed = np.where(np.repeat(lost, 2, axis=1), np.nan, x)
    return np.array([fill_lost(row, around) for row in tqdm(holed, desc='fill', mininterval=5)])


def mean_fill_error(x, lost, neighbours) -> np.ndarray:
    """|error| per lost pin of the plain six-neighbour mean (single pass; pins it cannot reach
    are left out)."""
    errors = []
    for row, mask in zip(x, lost, strict=True):
        if not mask.any():
            continue
        values = row.reshape(-1, 2).astype(np.float64)
        idx, mean = neighbour_mean(values, ~mask, neighbours, np.flatnonzero(mask))
        errors.append(np.hypot(*(mean - values[idx]).T))
    return np.concatenate(errors)


def fit_and_score(x, y, x_test, y_test, rows, plain, seeds):
    """Train the MDN on (x, y) once per seed; the mean over seeds of the MAE and RMS (mm) of
    its mode on the test set, on its ``rows`` (taps with filled pins) and on its ``plain``
    rows (the paper's no-aliasing subset)."""
    started = time.perf_counter()
    errors = []
    for seed in range(seeds):
        config = TrainConfig(**{**CONFIG, 'seed': seed})
        model, _ = train_model(config, x, y, 'position', progress=False)
        errors.append(model.predict(x_test).mode() - y_test)
    errors = np.array(errors)

    def mae(which):
        return float(np.mean(np.abs(errors[:, which]))) if which.any() else None

    return {
        'train_taps': int(len(y)),
        'mae_mm': mae(np.ones(len(y_test), bool)),
        'rms_mm': float(np.mean(np.sqrt(np.mean(errors**2, axis=1)))),
        'mae_filled_taps_mm': mae(rows),
        'mae_no_aliasing_mm': mae(plain),
        'mae_per_seed_mm': np.mean(np.abs(errors), axis=1).tolist(),
        'seconds': time.perf_counter() - started,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--taps', type=int, default=300, help='training taps per stimulus')
    parser.add_argument('--test-taps', type=int, default=150, help='test taps per stimulus')
    parser.add_argument('--seeds', type=int, default=2, help='training seeds averaged (2)')
    parser.add_argument('--quick', action='store_true', help='60 + 30 taps per stimulus')
    args = parser.parse_args(argv)
    if args.quick:
        args.taps, args.test_taps = 60, 30
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as scratch:
        sets = {}
        for name, taps, seed in (('train', args.taps, 1), ('test', args.test_taps, 2)):
            path = os.path.join(scratch, f'{name}.h5')
            generate(
                ['--stimuli', '1-9', '--taps-per-stimulus', str(taps), '--seed', str(seed)]
                + ['--out', path, '--quiet']
            )
            data = load_dataset(path)
            sets[name] = (data.displacement.astype(np.float64), data.position_mm.astype(float))
            plain = no_aliasing_mask(data, 'position')
    with TacTipSim() as sim:
        reference = sim.reference_positions()
    around, neighbours = Neighbourhood(reference), neighbour_table(reference)
    (x, y), (x_test, y_test) = sets['train'], sets['test']
    fit = dict(plain=plain, seeds=args.seeds)
    clean = fit_and_score(x, y, x_test, y_test, np.zeros(len(y_test), bool), **fit)
    print(
        f'nothing lost: {clean["train_taps"]} taps, MAE {clean["mae_mm"]:.3f} mm, '
        f'RMS {clean["rms_mm"]:.3f} mm of the mode, no-aliasing test taps MAE '
        f'{clean["mae_no_aliasing_mm"]:.3f} mm (mean of {args.seeds} seeds, '
        f'{clean["seconds"]:.0f} s)'
    )
    results = {'clean': clean, 'config': CONFIG}
    for case, (share, most) in CASES.items():
        rng = np.random.default_rng(7)
        lost, lost_test = (knock_out(len(v), reference, share, most, rng) for v in (y, y_test))
        filled, filled_test = fill_all(x, lost, around), fill_all(x_test, lost_test, around)
        truth = x_test.reshape(len(x_test), -1, 2)[lost_test]
        rule_error = np.hypot(*(filled_test.reshape(len(x_test), -1, 2)[lost_test] - truth).T)
        mean_error = mean_fill_error(x_test, lost_test, neighbours)
        rows = lost_test.any(axis=1)
        kept = ~lost.any(axis=1)
        a = fit_and_score(filled, y, filled_test, y_test, rows, **fit)
        b = fit_and_score(filled[kept], y[kept], filled_test, y_test, rows, **fit)
        keys = ('mae_mm', 'rms_mm', 'mae_filled_taps_mm', 'mae_no_aliasing_mm')
        ratio = {key: a[key] / b[key] for key in keys}
        results[case] = {
            'taps_losing_pins': {'train': int((~kept).sum()), 'test': int(rows.sum())},
            'pins_lost_test': int(lost_test.sum()),
            'fill_error_px': {
                'rule_mean': float(rule_error.mean()),
                'rule_rms': float(np.sqrt(np.mean(rule_error**2))),
                'neighbour_mean_mean': float(mean_error.mean()),
                'truth_mean': float(np.hypot(*truth.T).mean()),
            },
            'filled_all_taps': {**a, 'taps_dropped': 0},
            'all_matched_only': {**b, 'taps_dropped': int((~kept).sum())},
            'ratio_filled_over_dropped': ratio,
        }
        print(
            f'\n{case}: {share:.0%} of taps lose 1-{most} pins (rim-weighted); train '
            f'{(~kept).sum()} of {len(y)} taps, test {rows.sum()} of {len(y_test)} '
            f'({lost_test.sum()} pins)'
        )
        print(
            f'  filled values vs the truth: {rule_error.mean():.2f} px mean, '
            f'{np.sqrt(np.mean(rule_error**2)):.2f} px RMS (the plain 6-neighbour mean '
            f'{mean_error.mean():.2f} px; the lost pins moved {np.hypot(*truth.T).mean():.2f} px)'
        )
        print(
            f'  {"trained on":<22} {"taps":>5} {"dropped":>8} {"MAE":>7} {"RMS":>7} '
            f'{"MAE*":>7} {"MAE-na":>7}'
        )
        for label, score, dropped in (
            ('(a) all, filled', a, 0),
            ('(b) all-matched only', b, int((~kept).sum())),
        ):
            print(
                f'  {label:<22} {score["train_taps"]:>5} {dropped:>8} {score["mae_mm"]:>7.3f} '
                f'{score["rms_mm"]:>7.3f} {score["mae_filled_taps_mm"]:>7.3f} '
                f'{score["mae_no_aliasing_mm"]:>7.3f}'
            )
        print(
            f'  ratio a / b: MAE {ratio["mae_mm"]:.3f}, RMS {ratio["rms_mm"]:.3f}, MAE* '
            f'{ratio["mae_filled_taps_mm"]:.3f}, MAE-na {ratio["mae_no_aliasing_mm"]:.3f}'
        )
    print(
        '\nmm, mode of the MDN, mean of the seeds; the test set filled for both. MAE*: test taps '
        'with filled pins; MAE-na: the no-aliasing test taps (stimuli 1-8, |position| <= 10 mm)'
    )
    print(json.dumps(results, sort_keys=True))
    return 0


if __name__ == '__main__':
    sys.exit(main())

"""Batch inference rate of the three MDN models together (position, orientation, curvature).

What is timed is what the predictor publishes per tap: each model's forward pass
plus the mixture summaries in SI units (mode, mean, std, Huber entropy). Batch:
all taps in one call per model; baseline, side by side: the same work one tap
per call, as a node sees taps arrive. The rate depends on the architecture
only, so without --models three MDNs of the default architecture (2 x 256,
K = 5, 254 inputs; untrained weights) are built; with --models the given files
are used. Goal (issue 10): >= 10,000 taps/s for the three together.

Usage: .venv/bin/python benchmarks/mdn_inference.py [--models DIR] [--taps 9000] [--threads 1]
Last line: one JSON object of the figures.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'src' / 'mdn_perception'))
sys.path.insert(0, str(ROOT / 'src' / 'tactile_common'))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from mdn_perception.neural import MDNModel, Normalisation  # noqa: E402
from mdn_perception.predictor_core import PredictorCore, to_si  # noqa: E402
from mdn_perception.training import TrainConfig  # noqa: E402
from tqdm import tqdm  # noqa: E402

INPUTS = 254


def default_architecture_models() -> list[MDNModel]:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(512, INPUTS))
    config = TrainConfig(kind='mdn').to_dict()
    torch.manual_seed(0)
    models = []
    for quantity, y in (('position', x[:, 0]), ('orientation', x[:, 1]), ('curvature', x[:, 2])):
        models.append(MDNModel(quantity, INPUTS, config, Normalisation.fit(x, y)))
    return models


def summaries(core: PredictorCore, x: np.ndarray) -> None:
    """Forward passes and the SI summaries the predictor publishes."""
    for name, mixture in core.predict(x).items():
        to_si(mixture, name)


def best_rate(fn, taps: int, repeats: int) -> float:
    best = float('inf')
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return taps / best


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--models', help='model files or directory (default: built, untrained)')
    parser.add_argument('--taps', type=int, default=9000, help='taps per batch (default 9000)')
    parser.add_argument('--single', type=int, default=500, help='taps for the per-tap baseline')
    parser.add_argument('--threads', type=int, default=1, help='torch threads (default 1)')
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    core = (
        PredictorCore.from_paths(args.models)
        if args.models
        else PredictorCore(default_architecture_models())
    )
    x = np.random.default_rng(1).normal(scale=2.0, size=(args.taps, core.input_length))
    x = x.astype(np.float32)
    summaries(core, x[:64])  # warm-up
    batch_rate = best_rate(lambda: summaries(core, x), args.taps, repeats=5)
    forward_only = best_rate(lambda: core.predict(x), args.taps, repeats=5)

    def one_at_a_time():
        for row in tqdm(x[: args.single], desc='per-tap calls', leave=False):
            summaries(core, row)

    single_rate = best_rate(one_at_a_time, args.single, repeats=3)
    kinds = ', '.join(f'{q}: {m.kind}' for q, m in core.models.items())
    print(f'models: {kinds}; {core.input_length} inputs; torch threads {args.threads}')
    print(f'batch of {args.taps}, forward + SI summaries: {batch_rate:10.0f} taps/s')
    print(f'batch of {args.taps}, forward + mixture only:  {forward_only:10.0f} taps/s')
    print(f'baseline, one tap per call:                {single_rate:10.0f} taps/s')
    print(f'batch / per-tap: {batch_rate / single_rate:.1f}x; goal >= 10000 taps/s')
    figures = {
        'batch_taps_per_s': round(batch_rate),
        'batch_forward_only_taps_per_s': round(forward_only),
        'per_tap_taps_per_s': round(single_rate),
        'per_tap_ms': round(1e3 / single_rate, 3),
        'batch_over_per_tap': round(batch_rate / single_rate, 1),
        'batch_size': args.taps,
        'threads': args.threads,
        'goal_taps_per_s': 10000,
    }
    print(json.dumps(figures))
    return 0


if __name__ == '__main__':
    sys.exit(main())

"""Is a set collected through the graph as good as a generated one? collect on the simulated rig.

    .venv/bin/python benchmarks/collect.py [--stimuli 4-6] [--taps 50] [--train-seeds 5]

Brings up the simulated graph (``tactile_ws/up.sh --sim`` through the benchmarks' shared
``simulated_graph``), sets the bridge's and tracker's tap timing live, and runs ``ros2 run
tactile_tools collect`` (the paper's sampling over the stimuli). Then:

- time per tap (the collect report);
- displacement agreement: the collected taps against the simulator's noise-free fast path at
  the commanded labels (RMS px), beside the baseline of the simulator's own noise at the same
  labels (sim_tactip.fast_path, as benchmarks/live_vs_sim.py); the ratio says what the graph
  (rendering, detection, tracking) adds;
- training: a small position MDN trained on the collected set and one trained on the
  ``generate_dataset`` set with the same arguments (the same poses, the fast path's taps), a
  few seeds each, both tested on one generated test set (another seed, --test-taps per
  stimulus): position RMS (mode) of both and the ratio (goal: within 10 %).

Needs trained models for the graph's predictor (``tactile_ws/demo.sh`` trains them into
models/). Prints readable figures, then one JSON line.
"""

import os

for _name in ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ[_name] = '1'

import argparse  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from policies import simulated_graph  # noqa: E402
from processes import ROOT, under_env_sh  # noqa: E402

#: Tap timing set live on the graph: fast moves and wrist turns, 0.5 s settle so a loaded
#: machine's late camera frames are at depth, 1 s at depth for the tracker's 5 frames.
LIVE_PARAMS = {
    'bridge': {
        'travel_speed': 0.05,
        'tap_speed': 0.02,
        'angular_speed': 1.5,
        'settle': 0.5,
        'dwell': 1.0,
    },
    'tracker': {'tap_window_s': 1.0},
}
#: The small position MDN both sets train (seconds on 2 cores for ~100 taps).
TRAIN = {'hidden_layers': 2, 'units': 64, 'epochs': 300, 'patience': 30, 'batch_size': 32}


def sh(command: str, stderr=subprocess.PIPE, **kwargs):
    """``command`` under tactile_ws/env.sh, its stdout captured (stderr too unless told)."""
    return subprocess.run(
        ['bash', '-c', f'source {ROOT}/tactile_ws/env.sh && {command}'],
        stdout=subprocess.PIPE,
        stderr=stderr,
        text=True,
        **kwargs,
    )


def set_live_params() -> None:
    for node, values in LIVE_PARAMS.items():
        for name, value in values.items():
            done = sh(f'ros2 param set /{node} {name} {value}', timeout=60)
            if done.returncode != 0 or 'Set parameter successful' not in done.stdout:
                raise RuntimeError(f'ros2 param set /{node} {name}: {done.stdout}{done.stderr}')


def position_rms(train_path, test, seeds) -> list:
    """Position RMS (mode, mm) on ``test`` of MDNs trained on ``train_path``, one per seed."""
    import torch
    from mdn_perception.data import load_xy
    from mdn_perception.evaluation import score_mixture
    from mdn_perception.training import TrainConfig, train_model

    torch.set_num_threads(1)
    x, y = load_xy(train_path, 'position')
    x_test, y_test = test
    scores = []
    for seed in seeds:
        model, _ = train_model(TrainConfig(seed=seed, **TRAIN), x, y, 'position', progress=False)
        scores.append(score_mixture(model.predict(x_test), y_test)['rms_mode'])
    return scores


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--stimuli', default='4-6')
    parser.add_argument('--taps', type=int, default=50, help='taps per stimulus')
    parser.add_argument('--test-taps', type=int, default=300, help='test taps per stimulus')
    parser.add_argument('--seed', type=int, default=21)
    parser.add_argument('--train-seeds', type=int, default=5)
    parser.add_argument('--models', default=str(ROOT / 'models'))
    args = parser.parse_args(argv)
    under_env_sh(__file__)

    from mdn_perception.data import load_xy
    from sim_tactip.fast_path import FastPathReference
    from tactile_common.dataset import load_dataset

    sampling = (
        f'--stimuli {args.stimuli} --taps-per-stimulus {args.taps} --seed {args.seed} --batch 250'
    )
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        collected_path, generated_path = folder / 'collected.h5', folder / 'generated.h5'
        test_path = folder / 'test.h5'
        with simulated_graph(Path(args.models).resolve()):
            set_live_params()
            started = time.monotonic()
            # The progress bar (stderr) shows as it goes.
            run = sh(
                f'ros2 run tactile_tools collect {sampling} --out {collected_path} '
                '--observation-timeout 2 --server-timeout 120',
                None,
            )
            wall_s = time.monotonic() - started
        print(run.stdout[-2000:])
        if run.returncode != 0:
            return 1
        report = json.loads(Path(f'{collected_path}.report.json').read_text())
        for command in (
            f'ros2 run sim_tactip generate_dataset {sampling} --out {generated_path} --quiet',
            f'ros2 run sim_tactip generate_dataset --stimuli {args.stimuli} '
            f'--taps-per-stimulus {args.test_taps} --seed {args.seed + 1000} --out {test_path} '
            '--quiet',
        ):
            made = sh(command)
            if made.returncode != 0:
                print(made.stderr, file=sys.stderr)
                return 1

        collected = load_dataset(collected_path)
        generated = load_dataset(generated_path)
        same_poses = np.array_equal(collected.position_mm, generated.position_mm) and (
            np.array_equal(collected.orientation_deg, generated.orientation_deg)
        )
        with FastPathReference() as reference:
            agreement = reference.agreement(
                collected.displacement,
                collected.stimulus,
                collected.position_mm,
                collected.orientation_deg,
                4.0,
            )
        test = load_xy(test_path, 'position')
        seeds = range(args.train_seeds)
        trained = {
            'collected': position_rms(collected_path, test, seeds),
            'generated': position_rms(generated_path, test, seeds),
        }

    mean = {name: float(np.mean(values)) for name, values in trained.items()}
    figures = {
        'taps_planned': report['planned'],
        'taps_written': report['written'],
        'taps_skipped': report['skipped'],
        'retries': report['this_run']['retries'],
        's_per_tap': report['this_run']['s_per_tap'],
        'collect_wall_s': round(wall_s, 1),
        'same_poses_as_generate_dataset': bool(same_poses),
        'displacement_rms_px_collected_vs_fast_path': agreement['observed_rms_px'],
        'displacement_rms_px_baseline_marker_noise': agreement['baseline_rms_px'],
        'collected_over_baseline': agreement['ratio'],
        'position_rms_mm_collected': round(mean['collected'], 3),
        'position_rms_mm_generated': round(mean['generated'], 3),
        'position_rms_mm_per_seed': {k: [round(v, 3) for v in vs] for k, vs in trained.items()},
        'collected_over_generated': round(mean['collected'] / mean['generated'], 3),
        'test_taps': int(len(test[1])),
    }
    print(
        f"collect: {figures['taps_written']} of {figures['taps_planned']} taps written "
        f"({figures['taps_skipped']} skipped, {figures['retries']} retries), "
        f"{figures['s_per_tap']} s per tap, {figures['collect_wall_s']} s in all"
    )
    print(
        f"  displacements: {figures['displacement_rms_px_collected_vs_fast_path']} px RMS from "
        f"the noise-free fast path at the commanded labels; baseline (the simulator's own "
        f"noise) {figures['displacement_rms_px_baseline_marker_noise']} px; ratio "
        f"{figures['collected_over_baseline']}"
    )
    print(
        f'  position MDN ({args.train_seeds} seeds, tested on {figures["test_taps"]} generated '
        f"taps): trained on the collected set {figures['position_rms_mm_collected']} mm RMS, on "
        f"the generated set at the same poses {figures['position_rms_mm_generated']} mm; ratio "
        f"{figures['collected_over_generated']} (goal <= 1.10)"
    )
    print(json.dumps(figures))
    return 0


if __name__ == '__main__':
    sys.exit(main())

"""Throughput of the simulated TacTip on one core, against the issue's goals.

    .venv/bin/python benchmarks/sim_throughput.py [--quick]

Measures the marker-space fast path (taps/s, goal 500: 18,000 taps in under
40 s), the whole generate_dataset run writing HDF5, the renderer (frames/s,
goal 200), and the pose path a moving sim_camera uses (ray batch at each new
pose). Prints readable figures, then one JSON line.
"""

import os

# One core: the goal is stated for one, and other jobs share this machine.
for _name in ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ[_name] = '1'

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [
    os.path.join(ROOT, 'src', 'sim_tactip'),
    os.path.join(ROOT, 'src', 'tactile_common'),
]

import numpy as np  # noqa: E402
from sim_tactip.sim import TacTipSim  # noqa: E402

from sim_tactip import generate_dataset  # noqa: E402

GOAL_TAPS_PER_S = 500.0
GOAL_FRAMES_PER_S = 200.0


def best_of(repeats, function):
    """Shortest wall time of ``repeats`` calls (s)."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help='fewer taps and frames (smoke test)')
    args = parser.parse_args(argv)
    taps_per_stimulus = 200 if args.quick else 2000
    frames = 100 if args.quick else 1000
    poses = 20 if args.quick else 200
    repeats = 1 if args.quick else 3
    rng = np.random.default_rng(0)

    with TacTipSim(seed=0) as sim:
        for k in range(1, 10):  # ray-cast the per-stimulus profiles outside the timing
            sim.tap_batch(k, [0.0], [0.0])
        position = rng.uniform(-15, 15, taps_per_stimulus)
        orientation = rng.uniform(-90, 90, taps_per_stimulus)
        fast_s = best_of(
            repeats, lambda: [sim.tap_batch(k, position, orientation) for k in range(1, 10)]
        )
        taps = 9 * taps_per_stimulus

        sim.set_pose(0.001, 0.0, 0.006, 0.4)
        positions = [sim.marker_positions() for _ in range(16)]
        render_s = best_of(repeats, lambda: [sim.render(positions[i % 16]) for i in range(frames)])

        xs = rng.uniform(-0.015, 0.015, poses)
        thetas = rng.uniform(-1.5, 1.5, poses)

        def pose_path():
            for x, theta in zip(xs, thetas, strict=True):
                sim.set_pose(x, 0.0, 0.006, theta)
                sim.render(sim.marker_positions())

        pose_s = best_of(repeats, pose_path)

    with tempfile.TemporaryDirectory() as folder:
        out = os.path.join(folder, 'bench.h5')
        start = time.perf_counter()
        code = generate_dataset.main(
            [
                '--stimuli',
                '1-9',
                '--taps-per-stimulus',
                str(taps_per_stimulus),
                '--seed',
                '1',
                '--out',
                out,
                '--quiet',
            ]
        )
        generate_s = time.perf_counter() - start
        if code != 0:
            raise SystemExit('generate_dataset failed')

    figures = {
        'fast_path_taps_per_s': taps / fast_s,
        'fast_path_vs_goal': taps / fast_s / GOAL_TAPS_PER_S,
        'generate_dataset_taps': taps,
        'generate_dataset_s': generate_s,
        'generate_dataset_taps_per_s': taps / generate_s,
        'render_frames_per_s': frames / render_s,
        'render_vs_goal': frames / render_s / GOAL_FRAMES_PER_S,
        'moving_pose_frames_per_s': poses / pose_s,
        'quick': args.quick,
    }
    print(
        f'marker-space fast path : {figures["fast_path_taps_per_s"]:8.0f} taps/s '
        f'({taps} taps in {fast_s:.2f} s; goal {GOAL_TAPS_PER_S:.0f}, '
        f'x{figures["fast_path_vs_goal"]:.1f})'
    )
    print(
        f'generate_dataset (HDF5): {figures["generate_dataset_taps_per_s"]:8.0f} taps/s '
        f'({taps} taps in {generate_s:.2f} s incl. start-up; goal: 18000 taps < 40 s)'
    )
    print(
        f'renderer               : {figures["render_frames_per_s"]:8.0f} frames/s '
        f'(goal {GOAL_FRAMES_PER_S:.0f}, x{figures["render_vs_goal"]:.1f})'
    )
    print(
        f'pose path (new pose + rays + render): {figures["moving_pose_frames_per_s"]:6.0f} '
        f'frames/s (sim_camera with a moving controller)'
    )
    print(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in figures.items()}))


if __name__ == '__main__':
    main()

"""The simulated rig on simulated time against real time: collect and episodes, one run.

    .venv/bin/python benchmarks/sim_time.py [--taps-per-stimulus 10] [--episodes 100]
                                            [--speeds real,max]

For each speed (``real``: ``up.sh --sim``; ``max`` or N: ``up.sh --sim --speed ...``) it brings
up the whole simulated graph with the demo's models (bridge, tracker and camera at their
defaults: the motion that issue 23's 3.4 s a tap measured), and runs, unchanged:

- ``ros2 run tactile_tools collect`` of stimuli 4 and 6 x N taps (seed 11: the same poses at
  every speed): wall time, the ratio of real time's to each speed's (goal at max: >= 10x), the
  displacements against the simulator's noise-free fast path at those poses (RMS px, and the
  ratio to the simulator's own noise as test_collect_graph states it), and the RMS difference
  of each speed's set from real time's, tap by tap, against what two independent noisy taps
  differ by (sqrt 2 x the simulator's noise: ratio 1 = within the marker noise);
- ``ros2 run sequential_decision episodes --count E``: position and orientation RMS error of
  the accepted decisions with their bootstrap spread (standard deviation over resamples of
  the episodes), taps per episode, give-up rate and wall time.

Wall times are wall-clock; so are the latency figures the episodes print. The graph runs in
its own ROS domain, on a free port, with its runs directory in a temporary folder. Needs the
demo's models in models/ (tactile_ws/demo.sh). Prints readable figures, then one JSON line.
"""

import os

for _name in ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ[_name] = '1'

import argparse  # noqa: E402
import contextlib  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import socket  # noqa: E402
import subprocess  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from processes import ROOT, under_env_sh  # noqa: E402

DOMAIN_ID = '93'  # its own ROS domain: another graph on this machine uses the default one
STIMULI = '4,6'
SEED = '11'


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(('127.0.0.1', 0))
        return probe.getsockname()[1]


def environment(folder: Path) -> dict:
    return {
        **os.environ,
        'ROS_DOMAIN_ID': DOMAIN_ID,
        'TACTILE_RUNS_DIR': str(folder / 'runs'),
    }


def sh(command: str, env: dict, timeout: float | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        ['bash', '-c', f'source {ROOT}/tactile_ws/env.sh && {command}'],
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@contextlib.contextmanager
def graph(speed: str, models: Path, folder: Path):
    """up.sh --sim [--speed S] with the models on a free port; down.sh on leaving."""
    port = free_port()
    nodes = {
        'predictor': {'models': models},
        'decision': {'ambiguity_map': models / 'ambiguity.json'},
        'sim_controller': {'port': port},
        'bridge': {'port': port},
    }
    params = folder / f'graph-{speed}.yaml'
    params.write_text(
        (ROOT / 'tactile_ws/params/graph.yaml').read_text()
        + ''.join(
            f'{node}:\n  ros__parameters:\n'
            + ''.join(f'    {name}: {value}\n' for name, value in values.items())
            for node, values in nodes.items()
        )
    )
    env = environment(folder)
    speed_args = '' if speed == 'real' else f' --speed {speed}'
    up = sh(f'tactile_ws/up.sh --sim{speed_args} --params {params}', env)
    try:
        if up.returncode != 0:
            raise RuntimeError(f'up.sh failed:\n{up.stdout}\n{up.stderr}')
        yield env
    finally:
        sh('tactile_ws/down.sh', env)


def collect(env: dict, folder: Path, speed: str, taps: int) -> dict:
    from tactile_common.dataset import load_dataset

    out = folder / f'collect-{speed}.h5'
    started = time.monotonic()
    run = sh(
        f'ros2 run tactile_tools collect --stimuli {STIMULI} --taps-per-stimulus {taps} '
        f'--seed {SEED} --batch {taps} --out {out} --quiet',
        env,
        timeout=3600,
    )
    wall = time.monotonic() - started
    if run.returncode != 0:
        raise RuntimeError(f'collect at {speed} failed:\n{run.stdout[-2000:]}\n{run.stderr}')
    report = json.loads(Path(f'{out}.report.json').read_text())
    return {'wall_s': wall, 'written': report['written'], 'data': load_dataset(out)}


def episodes(env: dict, count: int) -> dict:
    started = time.monotonic()
    run = sh(f'ros2 run sequential_decision episodes --count {count}', env, timeout=7200)
    wall = time.monotonic() - started
    summary = json.loads(run.stdout.strip().splitlines()[-1])
    summary['wall_s'] = round(wall, 1)
    return summary


def rms_with_spread(errors, resamples: int = 2000, seed: int = 0) -> tuple:
    """(RMS, bootstrap standard deviation of the RMS) of these errors; (None, None) if none."""
    errors = np.asarray([e for e in errors if e is not None], dtype=float)
    if errors.size == 0:
        return None, None
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, errors.size, (resamples, errors.size))
    boot = np.sqrt(np.mean(errors[picks] ** 2, axis=1))
    return float(np.sqrt(np.mean(errors**2))), float(np.std(boot))


def accuracy(summary: dict) -> dict:
    """Position and orientation RMS (mm, deg) of the accepted localised decisions, with spread."""
    localised = [r for r in summary['results'] if r['accepted'] and r['outcome'] == 'localised']
    figures = {}
    for quantity in ('position', 'orientation'):
        rms, spread = rms_with_spread([r['errors'].get(quantity) for r in localised])
        figures[quantity] = {'rms': rms, 'spread': spread}
    return {
        'episodes': summary['episodes'],
        'localised': len(localised),
        'taps_per_episode': summary['taps_per_episode'],
        'give_up_rate': summary['give_up_rate'],
        'wall_s': summary['wall_s'],
        **figures,
    }


def rms_text(episodes_figures: dict, quantity: str, unit: str) -> str:
    r = episodes_figures[quantity]
    if r['rms'] is None:
        return f'{quantity} n/a'
    return f'{quantity} RMS {r["rms"]:.2f} +/- {r["spread"]:.2f} {unit}'


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--taps-per-stimulus', type=int, default=10, help='collect: 2 stimuli')
    parser.add_argument('--episodes', type=int, default=100, help='0: no episodes')
    parser.add_argument('--speeds', default='real,max', help="the first is the baseline")
    parser.add_argument('--models', default=str(ROOT / 'models'))
    args = parser.parse_args(argv)
    from sim_tactip.fast_path import FastPathReference

    speeds = args.speeds.split(',')
    models = Path(args.models).resolve()
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for speed in speeds:
            print(f'--- {speed}: bring-up, collect, episodes', flush=True)
            with graph(speed, models, folder) as env:
                results[speed] = {'collect': collect(env, folder, speed, args.taps_per_stimulus)}
                if args.episodes:
                    results[speed]['episodes'] = accuracy(episodes(env, args.episodes))
    base = results[speeds[0]]['collect']
    figures = {'taps': base['written'], 'speeds': {}}
    with FastPathReference() as reference:
        for speed in speeds:
            c = results[speed]['collect']
            d = c['data']
            labels = (d.stimulus, d.position_mm, d.orientation_deg, 4.0)
            agreement = reference.agreement(d.displacement, *labels)
            entry = {
                'collect_wall_s': round(c['wall_s'], 1),
                'wall_s_per_tap': round(c['wall_s'] / max(c['written'], 1), 2),
                'speedup_vs_' + speeds[0]: round(base['wall_s'] / c['wall_s'], 2),
                'fast_path_ratio': agreement['ratio'],
            }
            same = np.array_equal(d.position_mm, base['data'].position_mm)
            if speed != speeds[0] and same:
                diff = d.displacement - base['data'].displacement
                rms = float(np.sqrt(np.mean(diff**2)))
                entry['rms_diff_vs_' + speeds[0] + '_px'] = round(rms, 3)
                entry['diff_ratio_to_noise'] = round(
                    rms / (math.sqrt(2) * agreement['baseline_rms_px']), 3
                )
            if 'episodes' in results[speed]:
                entry['episodes'] = results[speed]['episodes']
            figures['speeds'][speed] = entry
    for speed, entry in figures['speeds'].items():
        print(
            f'{speed:>5}: collect {figures["taps"]} taps in {entry["collect_wall_s"]:.1f} s wall '
            f'({entry["wall_s_per_tap"]:.2f} s a tap), '
            f'{entry["speedup_vs_" + speeds[0]]:.2f}x {speeds[0]}; displacements '
            f'{entry["fast_path_ratio"]:.2f}x the simulator noise from its fast path'
            + (
                f'; vs {speeds[0]} tap by tap {entry["rms_diff_vs_" + speeds[0] + "_px"]:.3f} '
                f'px RMS = {entry["diff_ratio_to_noise"]:.2f}x two noisy taps\' difference'
                if 'diff_ratio_to_noise' in entry
                else ''
            )
        )
        e = entry.get('episodes')
        if e:
            print(
                f'       episodes: {e["episodes"]} in {e["wall_s"]:.0f} s wall, '
                f'{e["localised"]} localised, {rms_text(e, "position", "mm")}, '
                f'{rms_text(e, "orientation", "deg")}, {e["taps_per_episode"]} taps/episode, '
                f'give-up {e["give_up_rate"]}'
            )
    print(json.dumps(figures))
    return 0


if __name__ == '__main__':
    under_env_sh(__file__)
    raise SystemExit(main())

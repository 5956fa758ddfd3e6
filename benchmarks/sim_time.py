"""The simulated rig on simulated time against real time: collect and episodes, one run.

    .venv/bin/python benchmarks/sim_time.py [--taps-per-stimulus 10] [--episodes 100]
                                            [--runs real,max,max:defaults]

For each run (``real``: ``up.sh --sim``; ``max`` or N: ``up.sh --sim --speed ...``) it brings
up the whole simulated graph with the demo's models and runs, unchanged, the commands below.
Tap timing: ``benchmarks/collect.py``'s (fast moves, 0.5 s settle, 1 s at depth and a 1 s tap
window: what a loaded machine's real-time camera needs; with the bridge's 0.1 s / 0.25 s
defaults real-time collect loses taps here), the same at every speed; a run named
``SPEED:defaults`` keeps the bridge's and tracker's default settle, dwell and tap window (what
simulated time's lock-step makes enough) with the same fast moves. The first run is the
baseline. For each:

- ``ros2 run tactile_tools collect`` of stimuli 4 and 6 x N taps (seed 11: the same poses at
  every speed): wall time of the whole command and of its taps alone (collect's report, from
  the first tap), the ratio of real time's to each speed's (goal at max: >= 10x), the
  displacements against the simulator's noise-free fast path at those poses (RMS px, and the
  ratio to the simulator's own noise as test_collect_graph states it), and the RMS difference
  of each speed's set from real time's, tap by tap, against what two independent noisy taps
  differ by (sqrt 2 x the simulator's noise: ratio 1 = within the marker noise; the graph's
  detection error is in both runs, so this is above 1 even for two equally good runs) and
  against the two runs' own errors from the fast path (sqrt(a^2 + b^2): ratio 1 = the speeds
  differ by nothing but independent errors);
- ``ros2 run sequential_decision episodes --count E`` (the decision node's seed fixed: the same
  episodes at every speed): position and orientation RMS error of the accepted decisions
  with their bootstrap spread (standard deviation over resamples of the episodes), taps per
  episode, give-up rate and wall time.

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
#: benchmarks/collect.py's tap timing: fast moves, and long enough at depth for a loaded
#: machine's real-time camera to deliver the tracker's 5 frames.
MOVES = {'travel_speed': 0.05, 'tap_speed': 0.02, 'angular_speed': 1.5}
TIMING = {'bridge': {'settle': 0.5, 'dwell': 1.0}, 'tracker': {'tap_window_s': 1.0}}
SEED = '11'
#: The decision node's seed in every run: the same episode starts and re-tap draws at every
#: speed (its default 0 draws new ones each run, and position errors are heavy-tailed: a few
#: aliased taps whose mixture's mode flips with the noise, so two unpaired draws of 100
#: episodes differed by 2 bootstrap spreads at one speed).
EPISODE_SEED = 7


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


def graph_params(run: str, models: Path, port: int) -> str:
    """The graph's parameter file for one run: graph.yaml and this run's nodes' settings."""
    timing = run.partition(':')[2]
    nodes = {
        'predictor': {'models': models},
        'decision': {'ambiguity_map': models / 'ambiguity.json', 'seed': EPISODE_SEED},
        'sim_controller': {'port': port},
        'bridge': {'port': port, **MOVES, **({} if timing == 'defaults' else TIMING['bridge'])},
        'tracker': {} if timing == 'defaults' else TIMING['tracker'],
    }
    return (ROOT / 'tactile_ws/params/graph.yaml').read_text() + ''.join(
        f'{node}:\n  ros__parameters:\n'
        + ''.join(f'    {name}: {value}\n' for name, value in values.items())
        for node, values in nodes.items()
        if values
    )


@contextlib.contextmanager
def graph(run: str, models: Path, folder: Path):
    """up.sh --sim [--speed S] with the models on a free port; down.sh on leaving."""
    speed = run.partition(':')[0]
    params = folder / f'graph-{run.replace(":", "-")}.yaml'
    params.write_text(graph_params(run, models, free_port()))
    env = environment(folder)
    speed_args = '' if speed == 'real' else f' --speed {speed}'
    try:  # down.sh however the bring-up ends, an interrupted one included
        up = sh(f'tactile_ws/up.sh --sim{speed_args} --params {params}', env)
        if up.returncode != 0:
            raise RuntimeError(f'up.sh failed:\n{up.stdout}\n{up.stderr}')
        yield env
    finally:
        sh('tactile_ws/down.sh', env)


def collect(env: dict, folder: Path, speed: str, taps: int) -> dict:
    from tactile_common.dataset import load_dataset

    out = folder / f'collect-{speed.replace(":", "-")}.h5'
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
    return {
        'wall_s': wall,
        'taps_s': report['this_run']['elapsed_s'],  # collect's own: from its first tap
        'written': report['written'],
        'data': load_dataset(out),
    }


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
        errors = [abs(e) for r in localised if (e := r['errors'].get(quantity)) is not None]
        rms, spread = rms_with_spread(errors)
        # the RMS of tens of episodes is one or two outliers' (heavy tails): the median too
        median = float(np.median(errors)) if errors else None
        figures[quantity] = {'rms': rms, 'spread': spread, 'median': median}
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
    return f'{quantity} RMS {r["rms"]:.2f} +/- {r["spread"]:.2f} {unit} (median {r["median"]:.2f})'


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--taps-per-stimulus', type=int, default=10, help='collect: 2 stimuli')
    parser.add_argument('--episodes', type=int, default=100, help='0: no episodes')
    parser.add_argument(
        '--runs', default='real,max,max:defaults', help='the first is the baseline'
    )
    parser.add_argument(
        '--episode-runs', default='real,max', help='the runs that also run episodes'
    )
    parser.add_argument('--models', default=str(ROOT / 'models'))
    args = parser.parse_args(argv)
    from sim_tactip.fast_path import FastPathReference

    speeds = args.runs.split(',')
    episode_runs = set(args.episode_runs.split(','))
    models = Path(args.models).resolve()
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for speed in speeds:
            print(f'--- {speed}: bring-up, collect, episodes', flush=True)
            with graph(speed, models, folder) as env:
                results[speed] = {'collect': collect(env, folder, speed, args.taps_per_stimulus)}
                if args.episodes and speed in episode_runs:
                    results[speed]['episodes'] = accuracy(episodes(env, args.episodes))
    base = results[speeds[0]]['collect']
    figures = {'taps': base['written'], 'speeds': {}}
    with FastPathReference() as reference:
        for speed in speeds:
            c = results[speed]['collect']
            d = c['data']
            labels = (d.stimulus, d.position_mm, d.orientation_deg, 4.0)
            agreement = reference.agreement(d.displacement, *labels)
            if speed == speeds[0]:
                base_agreement = agreement
            entry = {
                'collect_wall_s': round(c['wall_s'], 1),
                'wall_s_per_tap': round(c['wall_s'] / max(c['written'], 1), 2),
                'speedup_vs_' + speeds[0]: round(base['wall_s'] / c['wall_s'], 2),
                'taps_s': c['taps_s'],
                'taps_speedup': round(base['taps_s'] / max(c['taps_s'], 1e-3), 2),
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
                own = math.hypot(agreement['observed_rms_px'], base_agreement['observed_rms_px'])
                entry['diff_ratio_to_own_errors'] = round(rms / own, 3)
            if 'episodes' in results[speed]:
                entry['episodes'] = results[speed]['episodes']
            figures['speeds'][speed] = entry
    for speed, entry in figures['speeds'].items():
        print(
            f'{speed:>5}: collect {figures["taps"]} taps in {entry["collect_wall_s"]:.1f} s wall '
            f'({entry["wall_s_per_tap"]:.2f} s a tap), '
            f'{entry["speedup_vs_" + speeds[0]]:.2f}x {speeds[0]} (the taps alone, from the '
            f'first: {entry["taps_s"]:.1f} s, {entry["taps_speedup"]:.2f}x); displacements '
            f'{entry["fast_path_ratio"]:.2f}x the simulator noise from its fast path'
            + (
                f'; vs {speeds[0]} tap by tap {entry["rms_diff_vs_" + speeds[0] + "_px"]:.3f} '
                f'px RMS = {entry["diff_ratio_to_noise"]:.2f}x two noisy taps\' difference, '
                f'{entry["diff_ratio_to_own_errors"]:.2f}x the two runs\' own errors'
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

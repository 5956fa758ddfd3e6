"""Soak: the whole simulated graph running episodes back to back for N minutes.

    .venv/bin/python benchmarks/soak.py --minutes 10 [--models models] [--batch 5]

Brings up the simulated graph (tactile_ws/up.sh --sim, predictor and decision
node pointed at the trained models), runs episodes through the decision
node's ``/decision/start`` in batches until the time is up, and prints per
node the resident memory (RSS) after the first batch and at the end and its
growth (goal: at most 20 MB per node over 10 minutes), the camera frames the
tracker did not take (dropped frames), the tracker's tap failures, the
decision node's tap and prediction timeouts, and the give-ups with their
reasons. Stops the graph with tactile_ws/down.sh. Last line: one JSON object.
"""

import os

for _name in ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ[_name] = '1'

import argparse  # noqa: E402
import json  # noqa: E402
import re  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections import Counter  # noqa: E402
from pathlib import Path  # noqa: E402

from processes import under_env_sh  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
GOAL_GROWTH_MB = 20.0


def rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f'/proc/{pid}/status').read_text().splitlines():
            if line.startswith('VmRSS:'):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def graph_params(models_dir: Path, folder: Path) -> Path:
    sys.path.insert(0, str(ROOT / 'benchmarks'))
    from policies import graph_model_params

    path = folder / 'graph.yaml'
    path.write_text(
        (ROOT / 'tactile_ws/params/graph.yaml').read_text() + graph_model_params(models_dir)
    )
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--minutes', type=float, default=10.0)
    parser.add_argument('--models', default=str(ROOT / 'models'))
    parser.add_argument('--batch', type=int, default=5, help='episodes per start call')
    args = parser.parse_args(argv)
    under_env_sh(__file__)

    import rclpy
    from sequential_decision.episodes_cli import EpisodeWatcher, run_episodes
    from tactile_common.plate import Plate

    models_dir = Path(args.models).resolve()
    runs = Path(tempfile.mkdtemp(prefix='soak-runs-'))
    env = {**os.environ, 'TACTILE_RUNS_DIR': str(runs)}
    params = graph_params(models_dir, runs)
    up = subprocess.run(
        ['bash', str(ROOT / 'tactile_ws/up.sh'), '--sim', '--params', str(params)],
        env=env,
        capture_output=True,
        text=True,
    )
    print(up.stdout)
    if up.returncode != 0:
        print(up.stderr, file=sys.stderr)
        subprocess.run(['bash', str(ROOT / 'tactile_ws/down.sh')], env=env)
        return 1
    pids = {p.stem: int(p.read_text()) for p in (runs / 'current').glob('*.pid')}
    rclpy.init()
    watcher = EpisodeWatcher(
        echo=lambda _line: None,
        status_topics=('/sim_camera/status', '/tracker/status', '/decision/status'),
    )
    plate = Plate.load()
    totals = Counter()
    give_up_reasons = Counter()
    baseline, samples, exited = {}, [], []
    started = time.monotonic()
    deadline = started + args.minutes * 60.0
    try:
        while time.monotonic() < deadline:
            summary = run_episodes(watcher, args.batch, 600.0, plate, echo=lambda _line: None)
            for key in ('episodes', 'accepted', 'given_up', 'taps'):
                totals[key] += summary[key]
            for decision in watcher.decisions[-summary['episodes'] :]:
                if not decision.accepted:
                    # The reason without its numbers, so that like reasons count together.
                    reason = decision.reason.split(': ', 1)[-1]
                    give_up_reasons[re.sub(r'[-+]?\d+(\.\d+)?', 'N', reason)[:90]] += 1
            memory = {name: rss_mb(pid) for name, pid in pids.items()}
            for name in [n for n, mb in memory.items() if mb is None and n not in exited]:
                exited.append(name)
                print(f'  {name} (pid {pids[name]}) has exited; see its log', flush=True)
            if not baseline:
                baseline = memory  # after one batch: models loaded, caches warm
            samples.append((round(time.monotonic() - started, 1), memory))
            elapsed = (time.monotonic() - started) / 60
            print(
                f'{elapsed:5.1f} min: {totals["episodes"]} episodes, '
                f'{totals["accepted"]} accepted, {totals["given_up"]} given up',
                flush=True,
            )
    finally:
        statuses = dict(watcher.statuses)
        watcher.destroy_node()
        rclpy.try_shutdown()
        down = subprocess.run(
            ['bash', str(ROOT / 'tactile_ws/down.sh')], env=env, capture_output=True, text=True
        )
        print(down.stdout)

    final = samples[-1][1] if samples else {}
    growth = {
        name: round(final[name] - baseline[name], 1)
        for name in final
        if final.get(name) is not None and baseline.get(name) is not None
    }
    camera = statuses.get('/sim_camera/status', {})
    tracker = statuses.get('/tracker/status', {})
    decision = statuses.get('/decision/status', {})
    frames_sent = int(camera.get('accepted.frames', 0))
    frames_taken = sum(int(v) for k, v in tracker.items() if k.startswith('accepted.'))
    figures = {
        'minutes': round((time.monotonic() - started) / 60, 2),
        **totals,
        'rss_mb_after_first_batch': baseline,
        'rss_mb_end': final,
        'rss_growth_mb': growth,
        'growth_goal_met': bool(growth) and max(growth.values()) <= GOAL_GROWTH_MB,
        'camera_frames': frames_sent,
        'tracker_frames': frames_taken,
        'dropped_frames': max(0, frames_sent - frames_taken),
        'tracker_tap_failures': {
            k.split('.', 1)[1]: int(v) for k, v in tracker.items() if k.startswith('tap_failures.')
        },
        'decision_tap_failures': int(decision.get('count.failures', 0)),
        'give_up_reasons': dict(give_up_reasons),
        'nodes_exited': exited,
    }
    print('== soak')
    for name in sorted(growth):
        print(
            f'  {name:15s} RSS {baseline[name]:7.1f} -> {final[name]:7.1f} MB '
            f'(growth {growth[name]:+.1f} MB)'
        )
    print(
        f"  frames: camera {frames_sent}, tracker {frames_taken}, "
        f"not taken {figures['dropped_frames']}"
    )
    print(f"  tracker tap failures: {figures['tracker_tap_failures'] or 'none'}")
    print(f"  decision node tap/prediction failures: {figures['decision_tap_failures']}")
    print(f"  give-ups: {dict(give_up_reasons) or 'none'}")
    print(json.dumps(figures))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

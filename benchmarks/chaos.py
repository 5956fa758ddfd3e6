"""Chaos: each node of the simulated graph killed with SIGKILL mid-run; does the graph heal?

    .venv/bin/python benchmarks/chaos.py [--nodes sim_controller,tracker] [--episodes 12]
        [--stimuli 4-5] [--taps 4] [--kill-at 12] [--no-collect] [--no-episodes]

Brings up the simulated graph with the demo's models (``tactile_ws/up.sh --sim --record``, each
node under its supervisor, which restarts what dies), runs an undisturbed baseline of
``episodes --count N`` and of ``collect``, then for each node in turn (controller, camera,
tracker, bridge, predictor, decision node) the same runs with that node killed (SIGKILL, as a
crash or a power cut) ``--kill-at`` seconds after the first episode began and 40 % of the
baseline's time into ``collect``. Measures, per kill:

- time until the graph is whole again: the killed node's new process (from its supervisor's
  state) and its first ``~/status`` heard after the kill (goal: within 10 s);
- episodes lost: given up in the run (beside the baseline's own give-ups), or not decided
  because the run stopped (the decision node's death: the CLI must say so) (goal: at most one
  per fault; the other episodes of the run finish);
- taps skipped by ``collect`` and whether the set is complete and its labels equal the
  undisturbed run's (goal: 0 skipped, complete, equal);

and, at the end, whether the run's ``--record`` recording (graph.mcap) is readable to its end
(complete, every message read, the last one within a few seconds of the graph's stop).
ROS domain 232 (above the tests' 0-231) unless ``--domain``. Needs models/ (tactile_ws/demo.sh).
Prints readable figures, then one JSON line.
"""

import os

for _name in ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ[_name] = '1'

import argparse  # noqa: E402
import json  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import yaml  # noqa: E402
from policies import graph_model_params  # noqa: E402
from processes import ROOT, stop_gently, under_env_sh  # noqa: E402

NODES = ['sim_controller', 'sim_camera', 'tracker', 'bridge', 'predictor', 'decision']
WHOLE_GOAL_S = 10.0
TAP_WINDOW_S = 2.0  # time at depth, and the tracker's window for a tap's 5 frames


class StatusWatcher:
    """Hears every node's ~/status in a thread: the wall time of each arrival, per node."""

    def __init__(self, names):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticStatus
        from rclpy.executors import SingleThreadedExecutor
        from tactile_common.qos import STATUS_QOS

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('chaos_watcher', context=self.context)
        self.heard = {name: [] for name in names}
        for name in names:
            self.node.create_subscription(
                DiagnosticStatus,
                f'/{name}/status',
                lambda _msg, name=name: self.heard[name].append(time.time()),
                STATUS_QOS,
            )
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def first_after(self, name: str, when: float) -> float | None:
        return next((t for t in list(self.heard[name]) if t > when), None)

    def close(self):
        self.executor.shutdown()
        self.thread.join(timeout=5)
        self.node.destroy_node()
        self.context.try_shutdown()


class Chaos:
    def __init__(self, run_dir: Path, env: dict, watcher: StatusWatcher):
        self.run_dir = run_dir
        self.env = env
        self.watcher = watcher

    def state(self, name: str) -> dict:
        try:
            return json.loads((self.run_dir / 'supervisors' / f'{name}.json').read_text())
        except (OSError, ValueError):
            return {}

    def kill(self, name: str) -> float:
        """SIGKILL the node's current process; the wall time of the kill."""
        pid = int((self.run_dir / f'{name}.pid').read_text())
        os.kill(pid, signal.SIGKILL)
        return time.time()

    def recovery(self, name: str, killed_at: float, timeout: float = 90.0) -> dict:
        """Seconds from the kill to the node's new process and to its first ~/status."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            state = self.state(name)
            started = state.get('started_at') or 0.0
            if state.get('state') == 'down':
                return {'restarted_s': None, 'whole_s': None, 'why': state.get('why_down')}
            if state.get('state') == 'running' and started > killed_at:
                heard = self.watcher.first_after(name, started)
                if heard is not None:
                    return {
                        'restarted_s': round(started - killed_at, 2),
                        'whole_s': round(heard - killed_at, 2),
                    }
            time.sleep(0.05)
        return {'restarted_s': None, 'whole_s': None, 'why': f'not whole after {timeout:g} s'}

    def wait_whole(self, timeout: float = 90.0) -> None:
        """Until every node runs and has spoken in the last 5 s (between runs)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            now = time.time()
            if all(
                self.state(n).get('state') == 'running'
                and (self.watcher.first_after(n, now - 5.0) is not None)
                for n in self.watcher.heard
            ):
                return
            time.sleep(0.2)
        raise RuntimeError(f'the graph is not whole after {timeout:g} s: see {self.run_dir}')

    def ros2(self, args: list) -> subprocess.Popen:
        return subprocess.Popen(
            ['bash', '-c', f'source {ROOT}/tactile_ws/env.sh && exec ros2 "$@"', 'ros2', *args],
            env={**self.env, 'PYTHONUNBUFFERED': '1'},  # its lines as they come
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )

    def run_with_kill(
        self, args: list, node: str | None, kill_at: float, timeout: float, after: str = ''
    ):
        """Run ``ros2 ARGS``, killing ``node`` ``kill_at`` s in: (lines, exit code, recovery,
        seconds). With ``after``, ``kill_at`` counts from the first output line holding it."""
        process = self.ros2(args)
        lines = []
        reader = threading.Thread(target=lambda: lines.extend(process.stdout), daemon=True)
        reader.start()
        recovery = None
        started = time.monotonic()
        try:
            if node:
                begun = started
                while after and process.poll() is None and not any(after in x for x in lines):
                    time.sleep(0.05)
                    begun = time.monotonic()
                while time.monotonic() - begun < kill_at and process.poll() is None:
                    time.sleep(0.05)
                if process.poll() is None:
                    recovery = self.recovery(node, self.kill(node))
                else:
                    recovery = {'restarted_s': None, 'whole_s': None, 'why': 'run ended first'}
            process.wait(timeout=max(timeout - (time.monotonic() - started), 1.0))
        except subprocess.TimeoutExpired:
            pass
        finally:
            stop_gently(process)  # a timeout or an interrupted benchmark: SIGINT, then SIGTERM
        reader.join(timeout=10)
        return lines, process.returncode, recovery, time.monotonic() - started


def episodes_figures(lines, code) -> dict:
    try:
        summary = json.loads(lines[-1])
    except (IndexError, ValueError):
        return {'exit_code': code, 'error': ''.join(lines[-5:]).strip()}
    results = summary.get('results', [])
    requested = summary.get('episodes_requested') or 0
    given_up = sum(1 for r in results if r.get('outcome') == 'gave_up')
    return {
        'exit_code': code,
        'requested': requested,
        'decided': len(results),
        'given_up': given_up,
        'lost': given_up + requested - len(results),  # given up, or never decided
        'give_up_reasons': [r.get('reason', '') for r in results if r.get('outcome') == 'gave_up'],
        'stopped': summary.get('stopped', ''),
        'wall_s': summary.get('wall_s'),
    }


def labels(path: Path):
    from tactile_common.dataset import load_dataset

    data = load_dataset(str(path), allow_incomplete=True)
    rows = zip(data.stimulus, data.position_mm, data.orientation_deg, strict=True)
    return sorted((int(s), round(float(x), 9), round(float(t), 9)) for s, x, t in rows)


def collect_figures(out: Path, code, baseline_labels=None) -> dict:
    report_path = Path(str(out) + '.report.json')
    figures = {'exit_code': code}
    try:
        report = json.loads(report_path.read_text())
    except (OSError, ValueError):
        report = {}
    figures['complete'] = bool(report.get('complete'))
    figures['skipped'] = report.get('skipped')
    figures['retries'] = report.get('retries')
    if out.exists():
        got = labels(out)
        figures['taps'] = len(got)
        if baseline_labels is not None:
            figures['labels_equal'] = got == baseline_labels
    return figures


def recording_figures(path: Path, stopped_at: float) -> dict:
    """Is the recording readable to its end? Complete, every message read, the last one near
    the graph's stop."""
    from tactip_driver.mcap_io import McapRecording

    figures = {'path': str(path), 'exists': path.exists()}
    if not path.exists():
        return figures
    try:
        recording = McapRecording(str(path))
        count, last_ns = 0, 0
        for message in recording.messages():
            count += 1
            last_ns = max(last_ns, message.log_time_ns)
        figures.update(
            complete=recording.complete,
            messages=count,
            last_message_before_stop_s=round(stopped_at - last_ns / 1e9, 2),
            readable=True,
        )
    except Exception as error:  # a broken file is the finding, not a crash of the benchmark
        figures.update(readable=False, error=f'{type(error).__name__}: {error}')
    return figures


def graph_params(models: Path, prediction_timeout: float) -> str:
    """The benchmarks' graph parameters (models, a free port, fast moves) with allowances for
    a loaded machine, so that the baseline loses nothing and a loss is the fault's: 2 s at
    depth for the tracker's 5 frames (at load 27-30 the camera gave 1-4 frames in 1 s and
    undisturbed runs lost taps), and the decision node's prediction timeout."""
    nodes = yaml.safe_load(graph_model_params(models))
    nodes['bridge']['ros__parameters']['dwell'] = TAP_WINDOW_S
    nodes['tracker']['ros__parameters']['tap_window_s'] = TAP_WINDOW_S
    nodes['decision']['ros__parameters']['prediction_timeout_s'] = prediction_timeout
    return yaml.safe_dump(nodes)


def keep(folder: Path | None, name: str, lines) -> None:
    if folder:
        folder.mkdir(parents=True, exist_ok=True)
        (folder / name).write_text(''.join(lines))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--nodes', default=','.join(NODES), help='nodes to kill, in turn')
    parser.add_argument('--episodes', type=int, default=12, help='episodes per run')
    parser.add_argument('--stimuli', default='4-5', help="collect's stimuli")
    parser.add_argument('--taps', type=int, default=4, help="collect's taps per stimulus")
    parser.add_argument(
        '--kill-at', type=float, default=12.0, help='s after the first episode has started'
    )
    parser.add_argument('--no-episodes', action='store_true')
    parser.add_argument('--no-collect', action='store_true')
    parser.add_argument('--models', type=Path, default=ROOT / 'models')
    parser.add_argument('--domain', default='232')
    parser.add_argument(
        '--prediction-timeout',
        type=float,
        default=15.0,
        help="the decision node's prediction_timeout_s (default 15, not 3: at load 30-40 the "
        '3 s let the baseline give up 10 of 12 episodes, which would hide what a fault costs)',
    )
    parser.add_argument(
        '--logs', type=Path, help="keep each run's output and the graph's logs in this folder"
    )
    args = parser.parse_args(argv)
    under_env_sh(__file__)
    from tqdm import tqdm

    nodes = [n for n in args.nodes.split(',') if n]
    unknown = set(nodes) - set(NODES)
    if unknown:
        parser.error(f'unknown nodes {sorted(unknown)}; the graph has {NODES}')
    if not (args.models / 'position.pt').exists():
        print(
            f'chaos: no models in {args.models} (tactile_ws/demo.sh trains them)', file=sys.stderr
        )
        return 1
    os.environ['ROS_DOMAIN_ID'] = args.domain
    figures = {'nodes': nodes, 'episodes_per_run': args.episodes, 'episodes': {}, 'collect': {}}
    figures['load_average_start'] = round(os.getloadavg()[0], 1)
    with tempfile.TemporaryDirectory(prefix='chaos-') as folder:
        folder = Path(folder)
        env = {**os.environ, 'TACTILE_RUNS_DIR': str(folder / 'runs')}
        params = folder / 'graph.yaml'
        params.write_text(
            (ROOT / 'tactile_ws/params/graph.yaml').read_text()
            + graph_params(args.models, args.prediction_timeout)
        )
        up = subprocess.run(
            ['bash', str(ROOT / 'tactile_ws/up.sh'), '--sim', '--record', '--params', str(params)],
            env=env,
            capture_output=True,
            text=True,
        )
        if up.returncode != 0:
            print(f'chaos: up.sh failed:\n{up.stdout}\n{up.stderr}', file=sys.stderr)
            return 1
        run_dir = (folder / 'runs' / 'current').resolve()
        watcher = StatusWatcher(NODES)
        chaos = Chaos(run_dir, env, watcher)
        try:
            chaos.wait_whole()
            plan = (0 if args.no_episodes else 1 + len(nodes)) + (
                0 if args.no_collect else 1 + len(nodes)
            )
            # each run's figures go to stdout as it ends (a long sweep cut short keeps them)
            bar = tqdm(total=plan, desc='chaos runs', unit='run', file=sys.stderr)
            if not args.no_episodes:
                episodes = [
                    'run',
                    'sequential_decision',
                    'episodes',
                    '--count',
                    str(args.episodes),
                ]
                for node in [None, *nodes]:
                    bar.set_postfix_str(f'episodes, kill {node or "nothing"}')
                    lines, code, recovery, _wall = chaos.run_with_kill(
                        episodes, node, args.kill_at, 60.0 * args.episodes, after='start over'
                    )
                    keep(args.logs, f'episodes-{node or "baseline"}.txt', lines)
                    result = episodes_figures(lines, code)
                    result['recovery'] = recovery
                    figures['episodes'][node or 'baseline'] = result
                    print(f'episodes, kill {node or "nothing"}: {json.dumps(result)}', flush=True)
                    bar.update()
                    chaos.wait_whole()
            if not args.no_collect:
                collect = [
                    *('run', 'tactile_tools', 'collect', '--stimuli', args.stimuli),
                    *('--taps-per-stimulus', str(args.taps), '--seed', '1', '--quiet'),
                ]
                base_out = folder / 'collect-baseline.h5'
                bar.set_postfix_str('collect, kill nothing')
                lines, code, _r, base_wall = chaos.run_with_kill(
                    [*collect, '--out', str(base_out)], None, 0.0, timeout=1800.0
                )
                keep(args.logs, 'collect-baseline.txt', lines)
                baseline_labels = labels(base_out) if base_out.exists() else None
                figures['collect']['baseline'] = {
                    **collect_figures(base_out, code),
                    'wall_s': round(base_wall, 1),
                }
                bar.update()
                for node in nodes:
                    out = folder / f'collect-{node}.h5'
                    bar.set_postfix_str(f'collect, kill {node}')
                    chaos.wait_whole()
                    lines, code, recovery, wall = chaos.run_with_kill(
                        [*collect, '--out', str(out)], node, 0.4 * base_wall, timeout=1800.0
                    )
                    keep(args.logs, f'collect-{node}.txt', lines)
                    figures['collect'][node] = {
                        **collect_figures(out, code, baseline_labels),
                        'recovery': recovery,
                        'wall_s': round(wall, 1),
                    }
                    figure = json.dumps(figures['collect'][node])
                    print(f'collect, kill {node}: {figure}', flush=True)
                    bar.update()
            bar.close()
            figures['removed_shm_segments'] = {
                n: chaos.state(n).get('removed_segments', 0) for n in NODES
            }
        finally:
            watcher.close()
            stopped_at = time.time()  # down.sh's SIGINT ends the publishers and the recorder
            down = subprocess.run(
                ['bash', str(ROOT / 'tactile_ws/down.sh')], env=env, capture_output=True, text=True
            )
            figures['down_clean'] = down.returncode == 0 and 'SIGKILL' not in down.stdout
        figures['load_average_end'] = round(os.getloadavg()[0], 1)
        figures['recording'] = recording_figures(run_dir / 'graph.mcap', stopped_at)
        figures['restarts_log'] = (run_dir / 'restarts.log').read_text().splitlines()
        for log in run_dir.glob('*.log'):
            keep(args.logs, log.name, log.read_text(errors='replace'))
    report(figures)
    print(json.dumps(figures))
    return 0


def report(figures: dict) -> None:
    whole = []
    print('\nepisodes (a kill --kill-at s into each run):')
    for name, run in figures['episodes'].items():
        recovery = run.get('recovery') or {}
        if recovery.get('whole_s') is not None:
            whole.append(recovery['whole_s'])
        print(
            f'  {name:15s} decided {run.get("decided")}/{run.get("requested")}, '
            f'given up {run.get("given_up")}, lost {run.get("lost")}, '
            f'exit {run.get("exit_code")}; '
            + (
                f'restarted in {recovery.get("restarted_s")} s, whole again in '
                f'{recovery.get("whole_s")} s'
                if recovery
                else 'undisturbed'
            )
            + (f'; stopped: {run["stopped"]}' if run.get('stopped') else '')
        )
    print('collect (a kill 40 % into the baseline time):')
    for name, run in figures['collect'].items():
        recovery = run.get('recovery') or {}
        if recovery.get('whole_s') is not None:
            whole.append(recovery['whole_s'])
        print(
            f'  {name:15s} {run.get("taps")} taps, complete {run.get("complete")}, skipped '
            f'{run.get("skipped")}, labels equal to the baseline '
            f'{run.get("labels_equal", "-")}, exit {run.get("exit_code")}, {run.get("wall_s")} s'
            + (f'; whole again in {recovery.get("whole_s")} s' if recovery else '')
        )
    if whole:
        figures['whole_again_max_s'] = max(whole)
        met = 'met' if max(whole) <= WHOLE_GOAL_S else 'NOT met'
        print(f'graph whole again: at most {max(whole):.1f} s (goal {WHOLE_GOAL_S:g} s: {met})')
    recording = figures['recording']
    print(
        f'recording: readable {recording.get("readable")}, complete {recording.get("complete")}, '
        f'{recording.get("messages")} messages, the last '
        f'{recording.get("last_message_before_stop_s")} s before the stop'
    )
    print(f'down.sh clean (no SIGKILL): {figures["down_clean"]}')
    print(
        f'load average (1 min) at the start {figures["load_average_start"]}, '
        f'at the end {figures["load_average_end"]} (2 cores)'
    )


if __name__ == '__main__':
    sys.exit(main())

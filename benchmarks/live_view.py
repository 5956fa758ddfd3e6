#!/usr/bin/env python3
"""Benchmark of the Foxglove live view: what a viewer costs the tracker.

sim_camera (30 Hz) and tracker_node run as their own processes. In each round the tracker's
frame rate (from its ~/status frame counter) is measured three ways, side by side:

- baseline: no live view at all;
- viewer: live_view running and one viewer subscribed to every channel (images, debug image,
  marker annotations, scene, health, ...), reading as fast as it can;
- viewer + stalled viewer: a second viewer subscribes to everything and never reads (the live
  view must drop its backlog, not queue it).

Ratios are of the with-viewer rates to the baseline of the same round, then the median over
rounds; the goal is >= 0.95. Also printed: the camera's rate in each condition (the tracker
keeps up with it, so its rate is capped there, and a camera slowed by a busy machine slows it
too), the tracker's own per-frame work, what the viewer received and the live view's CPU use.
The machine is shared, so rounds alternate the conditions.

Run: .venv/bin/python benchmarks/live_view.py [--rounds 3 --window 10]. Last line: JSON.
(Needs the built workspace; the measurement runs under tactile_ws/env.sh in a child process,
ROS_DOMAIN_ID 27.)
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import threading
import time

from processes import stop_gently

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), '..'))
DOMAIN = 27


def executable(package: str, name: str) -> str:
    return os.path.join(ROOT, 'install', package, 'lib', package, name)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def start(package, name, node_name, params=None, log_dir='/tmp'):
    args = [executable(package, name), '--ros-args', '-r', f'__node:={node_name}']
    for key, value in (params or {}).items():
        args += ['-p', f'{key}:={value}']
    log = open(os.path.join(log_dir, f'live_view_bench_{node_name}.log'), 'w')
    return subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT)


def cpu_seconds(pid: int) -> float:
    with open(f'/proc/{pid}/stat') as handle:
        fields = handle.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


class Counters:
    """Latest frame counters from the tracker's and the camera's ~/status."""

    def __init__(self, node):
        from diagnostic_msgs.msg import DiagnosticStatus
        from tactile_common.qos import STATUS_QOS

        self.lock = threading.Lock()
        self.latest = {}
        self.work_ms = float('nan')  # the tracker's median per-frame work, last 300 frames
        for name in ('tracker', 'sim_camera'):
            node.create_subscription(
                DiagnosticStatus, f'/{name}/status', self._on(name), STATUS_QOS
            )

    def _on(self, name):
        def callback(msg):
            values = {kv.key: kv.value for kv in msg.values}
            with self.lock:
                self.latest[name] = (time.monotonic(), int(values.get('accepted.frames', 0)))
                if 'detect_track_ms_median' in values:
                    self.work_ms = float(values['detect_track_ms_median'])

        return callback

    def snapshot(self):
        with self.lock:
            return dict(self.latest)


def rates(before, after) -> dict:
    return {
        name: (after[name][1] - before[name][1]) / (after[name][0] - before[name][0])
        for name in before
    }


class Viewer(threading.Thread):
    """A viewer subscribed to every channel, reading (or, stalled, never reading) in a thread."""

    def __init__(self, url, reading=True):
        super().__init__(daemon=True)
        from tactile_tools.foxglove_client import FoxgloveClient

        self.client = FoxgloveClient(url, timeout=30, keep=False)
        self.client.receive_for(1.0)
        self.client.subscribe(sorted(self.client.channels))
        self.reading = reading
        self.running = True
        if reading:
            self.start()

    def run(self):
        while self.running:
            try:
                self.client.receive_for(0.2)
            except Exception:  # the connection closed under us at the end
                return

    def counts(self):
        return dict(self.client.counts)

    def close(self):
        self.running = False
        if self.reading:
            self.join(timeout=5)
        if self.reading:
            self.client.close()
        else:
            self.client.ws.socket.close()


def measure(counters, window_s):
    """Frame rates over the window, and the tracker's per-frame work at its end."""
    before = counters.snapshot()
    time.sleep(window_s)
    return {**rates(before, counters.snapshot()), 'tracker_work_ms': counters.work_ms}


def probe(rounds: int, window_s: float, settle_s: float) -> dict:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    camera = start('sim_tactip', 'sim_camera', 'sim_camera')
    tracker = start('marker_tracker', 'tracker_node', 'tracker')
    rclpy.init()
    node = rclpy.create_node('live_view_benchmark')
    counters = Counters(node)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    results = []
    try:
        deadline = time.monotonic() + 60
        while len(counters.snapshot()) < 2:
            if time.monotonic() > deadline:
                raise RuntimeError('sim_camera and tracker did not report status within 60 s')
            time.sleep(0.2)
        time.sleep(settle_s)
        for index in range(rounds):
            print(f'round {index + 1}/{rounds}', file=sys.stderr, flush=True)
            baseline = measure(counters, window_s)
            port = free_port()
            view = start('tactile_tools', 'live_view', 'live_view', {'port': port})
            viewer = Viewer(f'ws://127.0.0.1:{port}')
            time.sleep(settle_s)
            cpu0, counts0, t0 = cpu_seconds(view.pid), viewer.counts(), time.monotonic()
            watched = measure(counters, window_s)
            elapsed = time.monotonic() - t0
            view_cpu = (cpu_seconds(view.pid) - cpu0) / elapsed
            received = {
                topic: (count - counts0.get(topic, 0)) / elapsed
                for topic, count in viewer.counts().items()
            }
            stalled = Viewer(f'ws://127.0.0.1:{port}', reading=False)
            time.sleep(settle_s)
            both = measure(counters, window_s)
            stalled.close()
            viewer.close()
            code = stop_gently(view)
            if code != 0:
                raise RuntimeError(f'live_view exited with {code}')
            results.append(
                {
                    'baseline': baseline,
                    'viewer': watched,
                    'viewer_and_stalled': both,
                    'live_view_cpu_cores': view_cpu,
                    'viewer_received_per_s': received,
                }
            )
    finally:
        executor.shutdown()
        spinner.join(timeout=5)
        node.destroy_node()
        rclpy.try_shutdown()
        stop_gently(tracker)
        stop_gently(camera)
    return {'rounds': results}


def median(values):
    values = sorted(values)
    middle = len(values) // 2
    return values[middle] if len(values) % 2 else (values[middle - 1] + values[middle]) / 2


def summarise(raw: dict, window_s: float) -> dict:
    rounds = raw['rounds']

    def tracker(condition):
        return [r[condition]['tracker'] for r in rounds]

    ratio = [r['viewer']['tracker'] / r['baseline']['tracker'] for r in rounds]
    ratio_stalled = [r['viewer_and_stalled']['tracker'] / r['baseline']['tracker'] for r in rounds]
    received = {
        topic: median([r['viewer_received_per_s'].get(topic, 0.0) for r in rounds])
        for topic in rounds[0]['viewer_received_per_s']
    }
    return {
        'rounds': len(rounds),
        'window_s': window_s,
        'camera_fps_baseline': [r['baseline']['sim_camera'] for r in rounds],
        'camera_fps_viewer': [r['viewer']['sim_camera'] for r in rounds],
        'camera_fps_viewer_and_stalled': [r['viewer_and_stalled']['sim_camera'] for r in rounds],
        'tracker_fps_baseline': tracker('baseline'),
        'tracker_fps_viewer': tracker('viewer'),
        'tracker_fps_viewer_and_stalled': tracker('viewer_and_stalled'),
        'ratio_viewer': median(ratio),
        'ratio_viewer_and_stalled': median(ratio_stalled),
        'ratio_viewer_min': min(ratio),
        'tracker_work_ms_baseline': median([r['baseline']['tracker_work_ms'] for r in rounds]),
        'tracker_work_ms_viewer': median([r['viewer']['tracker_work_ms'] for r in rounds]),
        'live_view_cpu_cores': median([r['live_view_cpu_cores'] for r in rounds]),
        'viewer_received_per_s': received,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--rounds', type=int, default=3, help='rounds of the three conditions')
    parser.add_argument('--window', type=float, default=10.0, help='seconds per measurement')
    parser.add_argument('--settle', type=float, default=3.0, help='seconds before measuring')
    parser.add_argument('--probe', action='store_true', help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.probe:
        print(json.dumps(probe(args.rounds, args.window, args.settle)))
        return 0
    if not os.path.exists(os.path.join(ROOT, 'install', 'setup.bash')):
        print(json.dumps({'skipped': 'workspace not built (run tactile_ws/setup.sh)'}))
        return 1
    env_sh = os.path.join(ROOT, 'tactile_ws', 'env.sh')
    command = (
        f'source {env_sh} && export ROS_DOMAIN_ID={DOMAIN} && exec python '
        f'{os.path.abspath(__file__)} --probe --rounds {args.rounds} --window {args.window} '
        f'--settle {args.settle}'
    )
    result = subprocess.run(['bash', '-c', command], stdout=subprocess.PIPE, text=True)
    lines = result.stdout.strip().splitlines()
    if result.returncode != 0 or not lines:
        print(json.dumps({'failed': f'measurement exited with {result.returncode}'}))
        return 1
    summary = summarise(json.loads(lines[-1]), args.window)
    print(f'live view cost, {summary["rounds"]} rounds of {args.window:g} s per condition:')
    for label, key in (
        ('no live view (baseline)', 'baseline'),
        ('one viewer, all channels', 'viewer'),
        ('+ a stalled viewer', 'viewer_and_stalled'),
    ):
        tracker = ', '.join(f'{v:.2f}' for v in summary[f'tracker_fps_{key}'])
        camera = ', '.join(f'{v:.2f}' for v in summary[f'camera_fps_{key}'])
        print(f'  {label:26} tracker {tracker} frames/s (camera sent {camera})')
    print(
        f'  ratio viewer / baseline: median {summary["ratio_viewer"]:.3f}, '
        f'min {summary["ratio_viewer_min"]:.3f} (goal >= 0.95); with a stalled viewer too: '
        f'{summary["ratio_viewer_and_stalled"]:.3f}'
    )
    print(
        f'  tracker per-frame work (median, conversion + detection + tracking): '
        f'{summary["tracker_work_ms_baseline"]:.2f} ms without, '
        f'{summary["tracker_work_ms_viewer"]:.2f} ms with a viewer'
    )
    print(f'  live_view CPU while watched: {summary["live_view_cpu_cores"]:.2f} cores')
    print(
        '  viewer received per second: '
        + ', '.join(f'{t} {r:.1f}' for t, r in sorted(summary['viewer_received_per_s'].items()))
    )
    print(json.dumps(summary))
    return 0


if __name__ == '__main__':
    sys.exit(main())

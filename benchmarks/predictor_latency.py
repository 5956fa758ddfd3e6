"""Predictor latency across processes: TapObservation published -> TactilePrediction received.

The predictor runs as its own process (``ros2 run mdn_perception predictor_node``);
this process publishes one 254-value TapObservation at a time on /tactip/tap and
times until the TactilePrediction with that tap_id arrives on /tactip/prediction
(same clock, so the figure includes both DDS hops and the three models).
Baseline, side by side: an echo process that republishes each TapObservation
unchanged (on its own topic, so neither process sees the other's taps), i.e. the
transport round trip alone. Taps go to the predictor and the echo in turn (one
each, alternately), so both see the same machine load. Printed: the hop as a
ratio to the echo's median and p99, and the node's own work per tap (median of
its ``predict_ms``, from the TapObservation callback's start to the publish returning),
with the same span's thread CPU time (``predict_cpu_ms``: the work without the time the
process waited for a core) and the publish call alone (``publish_ms``).
Then, in this process with the same models and taps as far apart: the node's path
(``PredictorCore.estimates``: for one tap of linear MDNs, ``TapKernel``) against the
per-model path (each model's ``predict``, then ``to_si``), median per tap, and the node's
path back to back (caches warm). The machine's load average is printed beside them.
Goals (issue 24): hop <= 1.3x the echo's median, p99 <= 1.5x the echo's p99,
the node's own work <= 0.5 ms median. Taps are random displacements clipped to
the range the models accept (so trained models with a stored input spread
answer them).

Models: --models DIR (default: models/ of the workspace if it holds *.pt files,
else three MDNs of the default architecture, untrained, saved to a temporary
directory: the cost depends on the architecture only).

Usage: .venv/bin/python benchmarks/predictor_latency.py [--taps 500] [--models DIR]
(re-runs itself under tactile_ws/env.sh; ROS_DOMAIN_ID 37). Last line: one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from processes import stop_gently, under_env_sh

ROOT = Path(__file__).resolve().parents[1]
DOMAIN = 37
GOAL_OVER_ECHO_MEDIAN = 1.3
GOAL_OVER_ECHO_P99 = 1.5
GOAL_NODE_MS = 0.5
GAP_NOTE = 'taps as far apart as above, without the message'

ECHO = """
import sys
from rclpy.node import Node
from tactile_common.node_support import spin_node
from tactile_common.qos import EVENT_QOS
from tactile_msgs.msg import TapObservation

class Echo(Node):
    def __init__(self):
        super().__init__('latency_echo')
        pub = self.create_publisher(TapObservation, '/tactip/tap/echo', EVENT_QOS)
        self.create_subscription(TapObservation, '/latency/tap', pub.publish, EVENT_QOS)

sys.exit(spin_node(Echo))
"""


def models_dir(requested: str | None, scratch: str) -> str:
    if requested:
        return requested
    default = ROOT / 'models'
    if default.is_dir() and any(default.glob('*.pt')):
        return str(default)
    sys.path.insert(0, str(ROOT / 'benchmarks'))
    from mdn_inference import default_architecture_models
    from mdn_perception.model_file import save_model

    for model in default_architecture_models():
        save_model(model, Path(scratch) / f'{model.quantity}.pt')
    return scratch


def accepted_range(models: str):
    """(low, high) per input that the predictor's models accept."""
    from mdn_perception.predictor_core import PredictorCore

    core = PredictorCore.from_paths(models)
    return core.accept_low, core.accept_high


def round_trip(node, executor, publisher, received: dict, tap_id: int, values) -> float | None:
    """Publish one observation; seconds until ``received`` has its answer (None: none in 1 s)."""
    from tactile_msgs.msg import TapObservation

    msg = TapObservation(tap_id=tap_id, n_markers=127, n_tracked=127, frames_averaged=5)
    msg.header.stamp = node.get_clock().now().to_msg()
    msg.displacement = values
    sent = time.perf_counter()
    publisher.publish(msg)
    deadline = sent + 1.0
    while tap_id not in received and time.perf_counter() < deadline:
        executor.spin_once(timeout_sec=0.05)
    return received.pop(tap_id) - sent if tap_id in received else None


def measure(node, executor, legs, ids: range, label: str, gap_s: float, bounds):
    """Each tap id to every leg (publisher, received) in turn; per leg, the round trips."""
    from array import array

    import numpy as np
    from tqdm import tqdm

    rng = np.random.default_rng(0)
    times = [[] for _ in legs]
    for tap_id in tqdm(ids, desc=label, leave=False):
        tap = np.clip(rng.normal(scale=2.0, size=254), *bounds).astype(np.float32)
        values = array('f', tap.tobytes())
        for leg, (publisher, received) in zip(times, legs, strict=True):
            elapsed = round_trip(node, executor, publisher, received, tap_id, values)
            if elapsed is not None:
                leg.append(elapsed)
            time.sleep(gap_s)
    return times


def in_process_work(models: str, bounds, taps: int, gap_s: float) -> dict:
    """Median ms per tap in this process, taps ``gap_s`` apart (caches as cold as the node's):
    the node's path (core.estimates) against the per-model path (each model's predict, then
    to_si), alternately on the same taps; and the node's path back to back ('warm')."""
    import numpy as np
    from mdn_perception.predictor_core import PredictorCore, to_si
    from threadpoolctl import threadpool_limits
    from tqdm import tqdm

    threadpool_limits(1, user_api='blas')
    core = PredictorCore.from_paths(models)
    rng = np.random.default_rng(1)
    paths = {
        'node_path': core.estimates,
        'per_model': lambda x: [to_si(m, name) for name, m in core.predict(x).items()],
    }
    times = {name: [] for name in paths}
    taps = [
        np.clip(rng.normal(scale=2.0, size=254), *bounds).astype(np.float32) for _ in range(taps)
    ]
    for tap in tqdm(taps, desc='in-process', leave=False):
        for name, path in paths.items():
            started = time.perf_counter()
            path(tap)
            times[name].append(time.perf_counter() - started)
            time.sleep(gap_s)
    times['warm'] = []
    for tap in taps:
        started = time.perf_counter()
        core.estimates(tap)
        times['warm'].append(time.perf_counter() - started)
    return {name: percentile_ms(values, 50) for name, values in times.items()}


def percentile_ms(times, q):
    import numpy as np

    return round(float(np.percentile(np.array(times) * 1e3, q)), 3) if times else None


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--taps', type=int, default=500, help='taps per measurement')
    parser.add_argument('--models', help='model files or directory for the predictor')
    parser.add_argument('--rate', type=float, default=50.0, help='taps per second at most')
    args = parser.parse_args()
    under_env_sh(__file__)
    os.environ['ROS_DOMAIN_ID'] = str(DOMAIN)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

    import rclpy
    from diagnostic_msgs.msg import DiagnosticStatus
    from rclpy.executors import SingleThreadedExecutor
    from tactile_common.qos import EVENT_QOS, STATUS_QOS

    from tactile_msgs.msg import TactilePrediction, TapObservation

    scratch = tempfile.mkdtemp(prefix='predictor_latency_')
    models = models_dir(args.models, scratch)
    predictor = subprocess.Popen(
        ['ros2', 'run', 'mdn_perception', 'predictor_node', '--ros-args']
        + ['-p', f'models:={models}', '-p', 'status_period_s:=0.5'],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    echo = subprocess.Popen([sys.executable, '-c', ECHO])
    rclpy.init()
    node = rclpy.create_node('predictor_latency_probe')
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    received, echoed, status = {}, {}, []
    tap_pub = node.create_publisher(TapObservation, '/tactip/tap', EVENT_QOS)
    echo_pub = node.create_publisher(TapObservation, '/latency/tap', EVENT_QOS)
    node.create_subscription(
        TactilePrediction,
        '/tactip/prediction',
        lambda m: received.__setitem__(m.tap_id, time.perf_counter()),
        EVENT_QOS,
    )
    node.create_subscription(
        TapObservation,
        '/tactip/tap/echo',
        lambda m: echoed.__setitem__(m.tap_id, time.perf_counter()),
        EVENT_QOS,
    )
    node.create_subscription(DiagnosticStatus, '/predictor/status', status.append, STATUS_QOS)
    try:
        deadline = time.monotonic() + 120
        while not (status and node.count_publishers('/tactip/tap/echo')):
            if predictor.poll() is not None:
                print(predictor.stdout.read(), file=sys.stderr)
                raise SystemExit(f'predictor exited with {predictor.returncode}')
            if time.monotonic() > deadline:
                raise SystemExit('predictor or echo did not come up within 120 s')
            executor.spin_once(timeout_sec=0.1)
        gap = 1.0 / args.rate
        legs = [(tap_pub, received), (echo_pub, echoed)]
        bounds = accepted_range(models)
        measure(node, executor, legs, range(1, 21), 'warm-up', gap, bounds)
        ids = range(100, 100 + args.taps)
        predictor_times, echo_times = measure(node, executor, legs, ids, 'taps', gap, bounds)
        end = time.monotonic() + 2
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.1)
        values = {kv.key: kv.value for kv in status[-1].values}
        load_during = os.getloadavg()[0]
        work = in_process_work(models, bounds, min(args.taps, 300), gap)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        stop_gently(echo)
        stop_gently(predictor)
    figures = {
        'predictor_median_ms': percentile_ms(predictor_times, 50),
        'predictor_p99_ms': percentile_ms(predictor_times, 99),
        'predictor_answered': len(predictor_times),
        'echo_median_ms': percentile_ms(echo_times, 50),
        'echo_p99_ms': percentile_ms(echo_times, 99),
        'echo_answered': len(echo_times),
        'node_predict_ms_median': float(values.get('predict_ms_median', 'nan')),
        'node_predict_cpu_ms_median': float(values.get('predict_cpu_ms_median', 'nan')),
        'node_publish_ms_median': float(values.get('publish_ms_median', 'nan')),
        'taps': args.taps,
        'models': values.get('models', ''),
        'load_average_1min': round(load_during, 1),
        'in_process_node_path_ms_median': work['node_path'],
        'in_process_per_model_ms_median': work['per_model'],
        'in_process_warm_ms_median': work['warm'],
        'goal_over_echo_median': GOAL_OVER_ECHO_MEDIAN,
        'goal_over_echo_p99': GOAL_OVER_ECHO_P99,
        'goal_node_ms_median': GOAL_NODE_MS,
    }
    if figures['echo_median_ms'] and figures['predictor_median_ms']:
        figures['predictor_over_echo_median'] = round(
            figures['predictor_median_ms'] / figures['echo_median_ms'], 2
        )
        figures['predictor_over_echo_p99'] = round(
            figures['predictor_p99_ms'] / figures['echo_p99_ms'], 2
        )
    print(f'models: {figures["models"]}; {args.taps} taps at most {args.rate:g}/s, one at a time')
    print(f'load average (1 min) at the end of the taps: {figures["load_average_1min"]}')
    print(
        f'predictor: median {figures["predictor_median_ms"]} ms, p99 {figures["predictor_p99_ms"]}'
        f' ms ({len(predictor_times)}/{args.taps} answered)'
    )
    print(
        f'baseline echo (transport only): median {figures["echo_median_ms"]} ms, '
        f'p99 {figures["echo_p99_ms"]} ms ({len(echo_times)}/{args.taps} answered)'
    )
    if 'predictor_over_echo_median' in figures:
        print(
            f'hop / echo: median {figures["predictor_over_echo_median"]}x '
            f'(goal <= {GOAL_OVER_ECHO_MEDIAN}x), p99 {figures["predictor_over_echo_p99"]}x '
            f'(goal <= {GOAL_OVER_ECHO_P99}x)'
        )
    print(
        f'node\'s own work per tap (check, models, summaries, message, publish): '
        f'{figures["node_predict_ms_median"]} ms median (goal <= {GOAL_NODE_MS} ms); its '
        f'thread\'s CPU time {figures["node_predict_cpu_ms_median"]} ms; the publish call '
        f'alone {figures["node_publish_ms_median"]} ms'
    )
    print(
        f'in this process, {GAP_NOTE}: node\'s path {work["node_path"]} ms median, per-model '
        f'path {work["per_model"]} ms ({work["per_model"] / work["node_path"]:.2f}x); node\'s '
        f'path back to back (warm) {work["warm"]} ms'
    )
    print(json.dumps(figures))
    return 0


if __name__ == '__main__':
    sys.exit(main())

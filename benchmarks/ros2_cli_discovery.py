"""Does a fresh ``ros2`` process see a node and a topic started just before, and how long does
it take to say so?

A publisher node (tests/foundation/sample_publisher.py, its own process) starts
``--lead`` seconds (default 2) before the first run. Then, ``--runs`` times, each
variant runs as a new process, as when a user types the command, and counts as a
hit when its output lists /sample_publisher (node list) or /tactip/prediction
(topic list). Variants, in turn within each round so that all see the same load:

  fixed   the verbs before issue 19: spin a fixed 1.5 s (node list) / 1.0 s
          (topic list), then list (the baseline)
  settle  wait until discovery settles, without the quick-discovery profile
  cli     the verbs as shipped: ``ros2 node list`` / ``ros2 topic list``
          (settle + quick-discovery profile); also ``ros2 topic info -v`` and
          ``ros2 param get`` against the publisher

Printed: hits out of runs and the median / max wall time of each, the shipped
verbs' median time as a ratio to the fixed wait's. Goal (issue 19): 20 of 20.

Usage: .venv/bin/python benchmarks/ros2_cli_discovery.py [--runs 20] [--lead 2.0]
(re-runs itself under tactile_ws/env.sh; ROS_DOMAIN_ID 26). Last line: one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from processes import stop_gently, under_env_sh

ROOT = Path(__file__).resolve().parents[1]
DOMAIN = 26
NODE, TOPIC = '/sample_publisher', '/tactip/prediction'

_FIXED = (
    'from tactile_common.cli import GraphClient\n'
    'g = GraphClient()\n'
    'g.spin_for({seconds})\n'
    'print("\\n".join({listing}))\n'
    'g.close()\n'
)
_SETTLE = (
    'from tactile_common.cli import DISCOVERY_BOUND_S, GraphClient\n'
    'g = GraphClient(quick_discovery=False)\n'
    'g.settle(DISCOVERY_BOUND_S, lambda: {listing})\n'
    'print("\\n".join({listing}))\n'
    'g.close()\n'
)
_NODES = 'g.node_names()'
_TOPICS = 'sorted(name for name, _types in g.node.get_topic_names_and_types())'

# variant -> (command, line that makes a hit)
VARIANTS = {
    'fixed node list': (['python3', '-c', _FIXED.format(seconds=1.5, listing=_NODES)], NODE),
    'fixed topic list': (['python3', '-c', _FIXED.format(seconds=1.0, listing=_TOPICS)], TOPIC),
    'settle node list': (['python3', '-c', _SETTLE.format(listing=_NODES)], NODE),
    'settle topic list': (['python3', '-c', _SETTLE.format(listing=_TOPICS)], TOPIC),
    'cli node list': (['ros2', 'node', 'list'], NODE),
    'cli topic list': (['ros2', 'topic', 'list'], TOPIC),
    'cli topic info -v': (['ros2', 'topic', 'info', TOPIC, '-v'], 'Node name: sample_publisher'),
    'cli param get': (['ros2', 'param', 'get', NODE, 'rate_hz'], 'Double value is: 20.0'),
}


def run_once(command: list[str], expected: str) -> tuple[bool, float]:
    start = time.monotonic()
    result = subprocess.run(command, capture_output=True, text=True, timeout=60)
    elapsed = time.monotonic() - start
    lines = [line.strip() for line in result.stdout.splitlines()]
    return result.returncode == 0 and expected in lines, elapsed


def main() -> int:
    under_env_sh(__file__)
    from tqdm import tqdm

    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--runs', type=int, default=20)
    parser.add_argument('--lead', type=float, default=2.0, help='seconds the publisher leads')
    args = parser.parse_args()
    os.environ['ROS_DOMAIN_ID'] = str(DOMAIN)

    publisher = subprocess.Popen(
        [sys.executable, str(ROOT / 'tests' / 'foundation' / 'sample_publisher.py')]
    )
    results = {name: [] for name in VARIANTS}
    try:
        time.sleep(args.lead)
        for _ in tqdm(range(args.runs), desc='rounds', unit='round'):
            for name, (command, expected) in VARIANTS.items():
                results[name].append(run_once(command, expected))
    finally:
        stop_gently(publisher)

    summary = {}
    print(f'\nA publisher started {args.lead:g} s before the first of {args.runs} rounds')
    print(f'{"variant":20s} {"hits":>8s} {"median s":>9s} {"max s":>7s}')
    for name, runs in results.items():
        times = [elapsed for _hit, elapsed in runs]
        hits = sum(hit for hit, _elapsed in runs)
        summary[name] = {
            'hits': hits,
            'runs': len(runs),
            'median_s': round(statistics.median(times), 3),
            'max_s': round(max(times), 3),
        }
        print(
            f'{name:20s} {hits:>3d} / {len(runs):<3d} {statistics.median(times):9.2f} '
            f'{max(times):7.2f}'
        )
    for verb in ('node list', 'topic list'):
        ratio = summary[f'cli {verb}']['median_s'] / summary[f'fixed {verb}']['median_s']
        summary[f'cli {verb}']['median_vs_fixed'] = round(ratio, 2)
        print(f'{verb}: the shipped verb takes {ratio:.2f}x the fixed wait (median)')
    print(json.dumps({'benchmark': 'ros2_cli_discovery', 'lead_s': args.lead, **summary}))
    return 0


if __name__ == '__main__':
    sys.exit(main())

"""Command round-trip time of the RAPID client against the simulated controller (loopback).

Baseline: the labs' established client sends, sleeps a fixed 80 ms, then does
one recv; its per-command cost is at least 80 ms whatever the controller does.
Ours reads each reply to its exact length as soon as it arrives. Both run
here against the same in-process simulated controller (ROS-free), so the
figures are protocol + loopback cost only; a real IRC5 adds its own latency
and motion time to both.

Usage: .venv/bin/python benchmarks/abb_rapid_latency.py [--n 500]
Last line: one JSON object of the figures.
"""

from __future__ import annotations

import argparse
import json
import socket
import statistics
import sys
import time
from pathlib import Path

for _package in ('abb_rapid_bridge', 'tactile_common'):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'src' / _package))

from abb_rapid_bridge.client import RapidClient  # noqa: E402
from abb_rapid_bridge.protocol import Command  # noqa: E402
from abb_rapid_bridge.sim_core import KinematicArm, SimController  # noqa: E402
from abb_rapid_bridge.transforms import Frame  # noqa: E402
from tqdm import tqdm  # noqa: E402

from abb_rapid_bridge import protocol, transforms  # noqa: E402

FIXED_SLEEP_S = 0.08  # the established client's delay per command


def timed(fn, n, label):
    times = []
    for _ in tqdm(range(n), desc=label, leave=False):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    times.sort()
    return statistics.median(times) * 1e3, times[int(0.99 * (len(times) - 1))] * 1e3


def fixed_sleep_get_pose(sock):
    """The baseline's pattern: one send, a fixed sleep, one recv."""
    sock.sendall(protocol.encode_request(Command.GET_POSE))
    time.sleep(FIXED_SLEEP_S)
    sock.recv(4096)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        '--n', type=int, default=500, help='round trips per command (baseline: n/25)'
    )
    args = parser.parse_args(argv)

    arm = KinematicArm(
        Frame([0, 0, 0.03], transforms.IDENTITY), (-0.3, 0.3, -0.2, 0.2, 0.003, 0.3)
    )
    figures = {}
    with SimController(arm, port=0) as server:
        client = RapidClient('127.0.0.1', server.port)
        client.connect()
        here = client.get_pose()
        commands = {
            'info': client.info,
            'get_pose': client.get_pose,
            'get_joints': client.get_joints,
            'set_speed': lambda: client.set_speed(20.0, 30.0),
            'move_linear_zero_distance': lambda: client.move_linear(here),
        }
        print(f'RAPID client round trips against the simulated controller, n={args.n} each (ms)')
        for name, fn in commands.items():
            median, p99 = timed(fn, args.n, name)
            figures[f'{name}_median_ms'] = round(median, 3)
            figures[f'{name}_p99_ms'] = round(p99, 3)
            print(f'  {name:28s} median {median:7.3f}   p99 {p99:7.3f}')
        client.close()

        with socket.create_connection(('127.0.0.1', server.port)) as sock:
            n_base = max(4, args.n // 25)
            median, _ = timed(lambda: fixed_sleep_get_pose(sock), n_base, 'baseline')
            sock.sendall(protocol.encode_request(Command.CLOSE))
    figures['baseline_fixed_sleep_get_pose_median_ms'] = round(median, 3)
    figures['speedup_get_pose_vs_fixed_sleep'] = round(median / figures['get_pose_median_ms'], 1)
    print(
        f'  baseline (send, sleep 80 ms, recv) get_pose median {median:7.3f} ms '
        f'-> ours is {figures["speedup_get_pose_vs_fixed_sleep"]:.0f}x faster per command'
    )
    print(json.dumps(figures))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

"""The simulated rig on simulated time: collect through the graph at ``sim_speed max``.

Integration: sim_controller owns the time (``sim_speed: max``) and publishes /clock;
sim_camera, tracker and bridge run with ``use_sim_time``; ``ros2 run tactile_tools collect``,
unchanged, taps 2 stimuli x 2 taps at the bridge's default speeds, settle and dwell. Every tap
gets its 5 frames (none a tap needs is skipped however fast time runs), the displacements
match the simulator at those poses within its marker noise as at real time, and the stamps are
simulated time (seconds since the controller started, not the epoch).
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from isolation import domain, free_port
from tactile_common.dataset import load_dataset

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'abb_rapid_bridge'))
from abb_graph import Process  # noqa: E402

DOMAIN_ID = domain(47)
SAMPLING = ['--stimuli', '4,6', '--taps-per-stimulus', '2', '--seed', '11', '--batch', '2']
#: The bound test_collect_graph states for the real-time graph (the graph's own noise on top of
#: the simulator's marker noise).
MAX_RATIO = 2.0


def sim_time_graph(tmp_path, port, speed='max'):
    """sim_controller owning the time, and the camera, tracker and bridge following it."""
    sim = {'use_sim_time': True}
    return [
        Process(
            'abb_rapid_bridge',
            'sim_controller',
            {**sim, 'port': port, 'sim_speed': speed},
            DOMAIN_ID,
            tmp_path,
            node_name='sim_controller',
        ),
        Process('sim_tactip', 'sim_camera', sim, DOMAIN_ID, tmp_path, node_name='sim_camera'),
        Process('marker_tracker', 'tracker_node', sim, DOMAIN_ID, tmp_path, node_name='tracker'),
        Process(
            'abb_rapid_bridge',
            'bridge_node',
            {**sim, 'port': port},
            DOMAIN_ID,
            tmp_path,
            node_name='bridge',
        ),
    ]


@pytest.fixture
def graph(tmp_path):
    processes = sim_time_graph(tmp_path, free_port())
    yield processes
    for process in reversed(processes):
        process.stop()


def test_collect_at_max_speed_gets_every_frame_a_tap_needs(graph, tmp_path):
    from sim_tactip.fast_path import FastPathReference

    out = tmp_path / 'collected.h5'
    env = {**os.environ, 'ROS_DOMAIN_ID': str(DOMAIN_ID), 'OMP_NUM_THREADS': '1'}
    run = subprocess.run(
        ['ros2', 'run', 'tactile_tools', 'collect', *SAMPLING, '--out', str(out), '--quiet']
        + ['--server-timeout', '60', '--backoff-s', '1', '--retries', '3'],
        env=env,
        capture_output=True,
        text=True,
        timeout=240,
    )
    logs = '\n'.join(f'--- {p.log_path.name}\n{p.log()[-1500:]}' for p in graph)
    assert run.returncode == 0, run.stdout + run.stderr + logs
    report = json.loads(Path(f'{out}.report.json').read_text())
    assert report['complete'] and report['written'] == 4 and report['skipped'] == 0, report
    collected = load_dataset(out)
    assert set(collected.extra['frames_averaged']) == {5}
    labels = (collected.stimulus, collected.position_mm, collected.orientation_deg, 4.0)
    with FastPathReference() as reference:
        agreement = reference.agreement(collected.displacement, *labels)
    print(json.dumps({'at_the_poses': agreement}))
    assert agreement['ratio'] <= MAX_RATIO, (agreement, logs)
    assert 'simulated time at max speed' in graph[0].log()


def test_benchmark_runs_the_same_episodes_at_every_speed(tmp_path):
    """benchmarks/sim_time.py compares speeds on the same episodes: the decision node's seed is
    fixed and equal in every run's parameters (its default 0 draws new starts each run, and
    two unpaired draws of heavy-tailed position errors differed by 2 bootstrap spreads)."""
    import yaml

    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / 'benchmarks'))
    import sim_time

    seeds = {
        run: yaml.safe_load(sim_time.graph_params(run, tmp_path, 5000))['decision'][
            'ros__parameters'
        ].get('seed', 0)
        for run in ('real', 'max', 'max:defaults', '3')
    }
    assert len(set(seeds.values())) == 1 and seeds['real'] != 0, seeds

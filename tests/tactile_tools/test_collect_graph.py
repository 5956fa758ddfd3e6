"""collect on the simulated graph: what it writes is what the simulator gives at those poses.

Integration: sim_controller, sim_camera, tracker and bridge run as processes; ``ros2 run
tactile_tools collect`` taps 2 stimuli x 3 taps through the bridge, with the simulated controller
dropping its connection during one tap (the tap is retried) and, at a later tap's depth, killed
outright (``kill -9``) and started again 3 s later: collect pauses while the bridge says it is
not connected and retries the tap, so the set is complete with no tap skipped. The set's labels
are exactly ``generate_dataset``'s with the same arguments, and its displacements (rendered,
detected, tracked, averaged) lie as close to the simulator's noise-free fast path at those labels
as the simulator's own marker noise does; at other poses they do not.
"""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from isolation import domain, free_port
from tactile_common.dataset import load_dataset

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'abb_rapid_bridge'))
from abb_graph import Process  # noqa: E402

DOMAIN_ID = domain(41)
SAMPLING = ['--stimuli', '4,6', '--taps-per-stimulus', '3', '--seed', '11', '--batch', '3']
#: Stated bound: the graph (rendering, detection, tracking) may add this much to the simulator's
#: own marker noise (measured here 1.18 on 6 taps; live_vs_sim 1.16 on the demo's episodes).
MAX_RATIO = 2.0
#: The tap at whose depth the controller is killed, and how long it stays away (s).
KILL_AT_TAP, AWAY_S = 4, 3.0


@pytest.fixture(autouse=True)
def _domain(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(DOMAIN_ID))


def controller(port, log_dir, name='sim_controller'):
    # The 40th command since start (pose polls included) falls in a tap: the connection drops
    # half-way through a move, the bridge reconnects, collect retries the tap.
    return Process(
        'abb_rapid_bridge',
        'sim_controller',
        {'port': port, 'fault.drop_on_command': 40},
        DOMAIN_ID,
        log_dir,
        node_name=name,
    )


@pytest.fixture
def graph(tmp_path):
    port = free_port()
    processes = [
        controller(port, tmp_path),
        Process('sim_tactip', 'sim_camera', {}, DOMAIN_ID, tmp_path, node_name='sim_camera'),
        Process(
            'marker_tracker',
            'tracker_node',
            {'tap_window_s': 1.5},
            DOMAIN_ID,
            tmp_path,
            node_name='tracker',
        ),
        Process(
            'abb_rapid_bridge',
            'bridge_node',
            # The demo's fast moves and the fastest wrist turns the limits allow. A loaded
            # machine's camera renders late: with the default 0.1 s settle, frames rendered on
            # the way down were averaged (ratio 1.6-3.1 against 1.2 with 0.5 s); and 1.5 s at
            # depth so it still makes the tracker's 5 frames (at load 20 it made 2 in 1 s).
            {
                'port': port,
                'travel_speed': 0.05,
                'tap_speed': 0.02,
                'dwell': 1.5,
                'angular_speed': 1.5,
                'settle': 0.5,
                'pose_rate': 0.5,
            },
            DOMAIN_ID,
            tmp_path,
            node_name='bridge',
        ),
    ]
    yield processes, port
    for process in reversed(processes):
        process.stop()


def kill_the_controller_at_depth(ros, processes, port, log_dir) -> list:
    """At the AT_DEPTH of tap KILL_AT_TAP, SIGKILL the sim controller and start it again
    AWAY_S later (in a thread); the list gets the kill's time."""
    from tactile_common.qos import EVENT_QOS
    from tactile_common.tap_phase import AT_DEPTH

    from tactile_msgs.msg import TapEvent

    killed = []

    def on_event(event):
        if event.phase == AT_DEPTH and event.tap_id >= KILL_AT_TAP and not killed:
            processes[0].proc.send_signal(signal.SIGKILL)  # deliberately: a crashed controller
            killed.append(time.monotonic())

    probe = ros.node('kill_probe')
    probe.create_subscription(TapEvent, '/robot/tap_event', on_event, EVENT_QOS)

    def restart():
        while not killed:
            time.sleep(0.05)
        processes[0].stop()  # reaped, its log closed
        time.sleep(AWAY_S)
        processes[0] = controller(port, log_dir, 'sim_controller')

    threading.Thread(target=restart, daemon=True).start()
    return killed


def test_collect_agrees_with_the_simulator_at_the_commanded_poses(graph, tmp_path, ros):
    from sim_tactip.fast_path import FastPathReference

    from sim_tactip import generate_dataset

    processes, port = graph
    (tmp_path / 'restarted').mkdir()
    killed = kill_the_controller_at_depth(ros, processes, port, tmp_path / 'restarted')
    out = tmp_path / 'collected.h5'
    env = {**os.environ, 'ROS_DOMAIN_ID': str(DOMAIN_ID), 'OMP_NUM_THREADS': '1'}
    run = subprocess.run(
        [
            'ros2',
            'run',
            'tactile_tools',
            'collect',
            *SAMPLING,
            '--out',
            str(out),
            '--quiet',
            '--server-timeout',
            '60',
            '--backoff-s',
            '1',
            '--retries',
            '5',
            '--observation-timeout',
            '2',
        ],
        env=env,
        capture_output=True,
        text=True,
        timeout=240,
    )
    logs = '\n'.join(f'--- {p.log_path.name}\n{p.log()[-1500:]}' for p in processes)
    assert run.returncode == 0, run.stdout + run.stderr + logs
    report = json.loads(Path(f'{out}.report.json').read_text())
    assert report['complete'] and report['written'] == 6 and report['skipped'] == 0, report
    assert report['this_run']['retries'] >= 1, (report, logs)  # the dropped connection
    assert 'retries' in run.stdout
    # The kill: collect paused for the controller and went on, skipping nothing.
    assert killed and report['this_run']['pauses'] >= 1, (report, logs)
    assert 'paused' in run.stdout

    collected = load_dataset(out)
    generated_path = tmp_path / 'generated.h5'
    assert generate_dataset.main(SAMPLING + ['--out', str(generated_path), '--quiet']) == 0
    generated = load_dataset(generated_path)
    np.testing.assert_array_equal(collected.stimulus, generated.stimulus)
    np.testing.assert_array_equal(collected.position_mm, generated.position_mm)
    np.testing.assert_array_equal(collected.orientation_deg, generated.orientation_deg)
    np.testing.assert_array_equal(collected.lroc, generated.lroc)
    assert np.all(np.isfinite(collected.displacement))
    assert set(collected.extra['frames_averaged']) == {5}

    labels = (collected.stimulus, collected.position_mm, collected.orientation_deg, 4.0)
    with FastPathReference() as reference:
        agreement = reference.agreement(collected.displacement, *labels)
        elsewhere = reference.agreement(
            collected.displacement, labels[0], labels[1], labels[2] + 60.0, 4.0
        )
    print(json.dumps({'at_the_poses': agreement, 'turned_60_deg': elsewhere}))
    assert agreement['ratio'] <= MAX_RATIO, agreement
    # The comparison can tell poses apart: 60 deg off, the same taps are far outside the noise.
    assert elsewhere['ratio'] > 2 * MAX_RATIO, elsewhere

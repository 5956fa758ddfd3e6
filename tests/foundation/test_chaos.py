"""Chaos on the simulated graph: nodes killed with SIGKILL in the middle of collect (issue 23).

up.sh --sim --record, then collect of 2 x 6 taps. A few seconds in, the simulated controller is
killed (as a crash or a power cut would end it); once it is back, the tracker. Their
supervisors restart them and collect waits the faults out: the set is complete, no tap is
skipped, and its labels are the plan's (what an undisturbed run collects: the sampling is
seeded). After down.sh the recording is complete and readable to its end. The full sweep
(every node, episodes too, the recovery times) is benchmarks/chaos.py.
"""

import json
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
from isolation import domain
from process_state import running

from foundation.test_bringup import graph_params_on_a_free_port, run, started_pids

ROOT = Path(__file__).resolve().parents[2]
COLLECT = ['--stimuli', '4-5', '--taps-per-stimulus', '6', '--seed', '3', '--quiet']


def supervised(current: Path, name: str) -> dict:
    try:
        return json.loads((current / 'supervisors' / f'{name}.json').read_text())
    except (OSError, ValueError):
        return {}


def kill_and_wait_back(current: Path, name: str, collect: subprocess.Popen) -> int:
    """SIGKILL the node while collect runs; wait until its supervisor has it running again."""
    assert collect.poll() is None, 'collect ended before the fault'
    killed = int((current / f'{name}.pid').read_text())
    os.kill(killed, signal.SIGKILL)
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        state = supervised(current, name)
        if state.get('state') == 'running' and state.get('pid') != killed:
            assert running(state['pid']) and state['last_reason'] == 'killed by SIGKILL'
            return state['pid']
        time.sleep(0.1)
    raise AssertionError(f'{name} was not restarted: {supervised(current, name)}')


def planned_labels() -> list:
    """The plan's labels as the data set stores them (float32)."""
    from tactile_tools.collect import build_parser, prepare

    plan = prepare(build_parser().parse_args([*COLLECT, '--out', 'unused.h5']))[0]
    return [(t.stimulus, np.float32(t.position_mm), np.float32(t.orientation_deg)) for t in plan]


def collected_labels(path: Path) -> list:
    from tactile_common.dataset import load_dataset

    data = load_dataset(str(path))
    rows = zip(data.stimulus, data.position_mm, data.orientation_deg, strict=True)
    return [(int(s), np.float32(x), np.float32(t)) for s, x, t in rows]


def test_collect_waits_out_a_killed_controller_and_tracker_and_loses_no_tap(tmp_path):
    env = {
        **os.environ,
        'ROS_DOMAIN_ID': str(domain(29)),
        'TACTILE_RUNS_DIR': str(tmp_path / 'runs'),
    }
    params = graph_params_on_a_free_port(tmp_path, models=tmp_path / 'no-models')
    up_sh = ['bash', str(ROOT / 'tactile_ws/up.sh'), '--sim', '--record', '--timeout', '120']
    up = run([*up_sh, '--params', str(params)], env, timeout=240)
    pids = started_pids(up.stdout)
    current = tmp_path / 'runs' / 'current'
    out = tmp_path / 'set.h5'
    collect = subprocess.Popen(
        ['ros2', 'run', 'tactile_tools', 'collect', *COLLECT, '--out', str(out)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        time.sleep(8.0)  # a few taps in (or, on a slow machine, still starting: a fault too)
        kill_and_wait_back(current, 'sim_controller', collect)
        time.sleep(6.0)
        kill_and_wait_back(current, 'tracker', collect)
        output, _ = collect.communicate(timeout=400)
    finally:
        if collect.poll() is None:
            collect.send_signal(signal.SIGINT)
            collect.wait(timeout=30)
        down = run(['bash', str(ROOT / 'tactile_ws/down.sh')], env, timeout=120, check=False)
    assert collect.returncode == 0, output
    report = json.loads(Path(f'{out}.report.json').read_text())
    assert report['complete'] and report['skipped'] == 0, report
    assert collected_labels(out) == planned_labels()
    restarts = (current / 'restarts.log').read_text()
    assert re.search(r'sim_controller: pid \d+ killed by SIGKILL', restarts), restarts
    assert re.search(r'tracker: pid \d+ killed by SIGKILL', restarts), restarts

    assert down.returncode == 0 and 'SIGKILL' not in down.stdout + down.stderr, down.stdout
    assert not [n for n in pids if running(supervised(current, n).get('pid') or 0)]
    from tactip_driver.mcap_io import McapRecording

    recording = McapRecording(str(current / 'graph.mcap'))
    assert recording.complete
    taps = sum(1 for _ in recording.messages(['/tactip/tap']))
    assert taps >= len(planned_labels()), taps  # every collected tap (and any retried one)

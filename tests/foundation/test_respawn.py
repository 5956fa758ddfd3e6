"""The supervisor that restarts a node of the launch-free graph when it dies (issue 23).

Unit: the backoff and the limit on restarts in a window. Processes (no ROS): a command killed
with SIGKILL is restarted and the restart is recorded; one that keeps failing is left down
and reported; one that exits during the bring-up, or with --no-respawn, is not restarted;
SIGTERM stops the supervisor and leaves its command running (down.sh stops it next); a dead
node's shared-memory segments go unless a live process still has them open. Graph: the
simulated controller killed with SIGKILL is restarted by up.sh's supervisor, the bridge taps
through it again, status.sh shows the restart, and after down.sh nothing is restarted.
"""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from isolation import domain
from process_state import running
from tactile_common.supervisor import (
    RestartHistory,
    RestartPolicy,
    exit_reason,
    remove_dead_segments,
)

from foundation.test_bringup import graph_params_on_a_free_port, run, started_pids

ROOT = Path(__file__).resolve().parents[2]


def wait_for(predicate, timeout=30.0, what='condition'):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f'timed out after {timeout} s waiting for {what}')


def test_backoff_doubles_to_its_cap_and_a_long_run_resets_it():
    history = RestartHistory(RestartPolicy(max_restarts=100, window_s=1000.0))
    delays = [history.after_exit(now=float(i), ran_for_s=0.5) for i in range(8)]
    assert delays == [1.0, 2.0, 4.0, 8.0, 16.0, 30.0, 30.0, 30.0]
    assert history.after_exit(now=100.0, ran_for_s=45.0) == 1.0  # ran 45 s: stable again
    assert history.after_exit(now=101.0, ran_for_s=0.5) == 2.0  # the streak's second


def test_restarts_are_limited_within_the_window_then_allowed_again():
    history = RestartHistory(RestartPolicy(max_restarts=3, window_s=60.0))
    assert all(history.after_exit(now=t, ran_for_s=40.0) is not None for t in (0.0, 1.0, 2.0))
    assert history.after_exit(now=3.0, ran_for_s=40.0) is None  # a 4th within 60 s: left down
    assert history.after_exit(now=61.5, ran_for_s=40.0) == 1.0  # the first fell out of it


def test_exit_reasons_name_the_code_or_the_signal():
    assert exit_reason(1) == 'exited with code 1'
    assert exit_reason(0) == 'exited with code 0'
    assert exit_reason(-9) == 'killed by SIGKILL'
    assert exit_reason(-15) == 'killed by SIGTERM'


def supervise(run_dir: Path, name: str, command: list, *options, armed=True):
    (run_dir / 'supervisors').mkdir(parents=True, exist_ok=True)
    if armed:
        (run_dir / 'supervisors' / 'up').touch()
    return subprocess.Popen(
        [
            sys.executable,
            '-m',
            'tactile_common.supervisor',
            'run',
            '--name',
            name,
            '--run-dir',
            str(run_dir),
            '--armed-by',
            str(run_dir / 'supervisors' / 'up'),
            *options,
            '--',
            *command,
        ]
    )


def state(run_dir: Path, name: str) -> dict:
    try:
        return json.loads((run_dir / 'supervisors' / f'{name}.json').read_text())
    except (OSError, ValueError):
        return {}


def show(run_dir: Path):
    return subprocess.run(
        [sys.executable, '-m', 'tactile_common.supervisor', 'show', '--run-dir', str(run_dir)],
        capture_output=True,
        text=True,
        timeout=30,
    )


def test_a_killed_command_is_restarted_and_sigterm_leaves_it_running(tmp_path):
    supervisor = supervise(tmp_path, 'sleeper', ['sleep', '60'], '--first-delay', '0.1')
    child = None
    try:
        first = wait_for(lambda: state(tmp_path, 'sleeper').get('pid'), what='the first start')
        os.kill(first, signal.SIGKILL)
        wait_for(
            lambda: (
                state(tmp_path, 'sleeper').get('pid') not in (None, first)
                and state(tmp_path, 'sleeper')['state'] == 'running'
            ),
            what='the restart',
        )
        now = state(tmp_path, 'sleeper')
        child = now['pid']
        assert now['restarts'] == 1 and now['last_reason'] == 'killed by SIGKILL'
        assert now['last_exit_code'] == -9
        assert int((tmp_path / 'sleeper.pid').read_text()) == child and running(child)
        log = (tmp_path / 'restarts.log').read_text()
        assert re.search(
            rf'sleeper: pid {first} killed by SIGKILL after [0-9.]+ s; restart 1', log
        )
        assert '[supervisor]' in (tmp_path / 'sleeper.log').read_text()  # in the node's log too
        shown = show(tmp_path)
        assert shown.returncode == 0, shown.stdout
        assert f'sleeper: alive (pid {child}); restarts 1; last exit: killed by SIGKILL' in (
            shown.stdout
        )

        supervisor.send_signal(signal.SIGTERM)
        assert supervisor.wait(timeout=10) == 0
        assert running(child), 'the supervisor took its node down with it'
        assert state(tmp_path, 'sleeper')['state'] == 'stopped'
        os.kill(child, signal.SIGTERM)
        time.sleep(1.0)  # the supervisor is gone: nothing restarts it
        assert int((tmp_path / 'sleeper.pid').read_text()) == child
    finally:
        supervisor.kill()
        supervisor.wait()
        if child and running(child):
            os.kill(child, signal.SIGKILL)


def test_a_command_that_keeps_failing_is_left_down_and_reported(tmp_path):
    command = ['bash', '-c', 'echo cannot listen on 127.0.0.1:5000 >&2; exit 3']
    options = ('--first-delay', '0.05', '--max-restarts', '3', '--window', '60')
    supervisor = supervise(tmp_path, 'flaky', command, *options)
    assert supervisor.wait(timeout=30) == 1
    final = state(tmp_path, 'flaky')
    assert final['state'] == 'down' and final['restarts'] == 3
    assert final['why_down'] == 'gave up after 3 restarts in 60 s'
    assert final['last_reason'] == 'exited with code 3'
    assert final['last_log_line'] == 'cannot listen on 127.0.0.1:5000'
    delays = re.findall(r'restart \d in ([0-9.]+) s', (tmp_path / 'restarts.log').read_text())
    assert [float(d) for d in delays] == [0.05, 0.1, 0.2]
    shown = show(tmp_path)
    assert shown.returncode == 1
    assert 'flaky: DEAD, left down: gave up after 3 restarts in 60 s; restarts 3' in shown.stdout
    assert 'its log ended: cannot listen on 127.0.0.1:5000' in shown.stdout


@pytest.mark.parametrize(
    ('options', 'armed', 'why'),
    [
        ((), False, 'exited during the bring-up (not restarted)'),
        (('--no-respawn',), True, 'respawn off (--no-respawn)'),
    ],
)
def test_no_restart_during_the_bring_up_or_with_no_respawn(tmp_path, options, armed, why):
    supervisor = supervise(tmp_path, 'once', ['bash', '-c', 'exit 2'], *options, armed=armed)
    assert supervisor.wait(timeout=30) == 1
    final = state(tmp_path, 'once')
    assert (final['state'], final['restarts'], final['why_down']) == ('down', 0, why)
    reason = subprocess.run(
        [sys.executable, '-m', 'tactile_common.supervisor', 'exit-reason']
        + ['--run-dir', str(tmp_path), '--name', 'once'],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert reason.stdout.strip() == 'exited with code 2'


def test_a_dead_nodes_segments_go_unless_a_live_process_has_them_open():
    tag = f'g1test{os.getpid()}'
    names = [
        f'fastrtps_{tag}a',  # the dead node's own segment, nobody else's
        f'fastrtps_{tag}a_el',
        f'fastrtps_{tag}b',  # still open in a live process
        f'fastrtps_port{tag}',  # a port and its mutex: the mutex goes with the port
        f'sem.fastrtps_port{tag}_mutex',
        f'other_{tag}',  # not Fast DDS: never touched
    ]
    shm = Path('/dev/shm')
    for name in names:
        (shm / name).write_bytes(b'x')
    holder = subprocess.Popen(['sleep', '60'], stdin=open(shm / f'fastrtps_{tag}b'))
    try:
        time.sleep(0.2)
        removed = remove_dead_segments(set(names))
        assert sorted(removed) == sorted([names[0], names[1], names[3], names[4]])
        assert (shm / names[2]).exists() and (shm / names[5]).exists()
    finally:
        holder.kill()
        holder.wait()
        for name in names:
            (shm / name).unlink(missing_ok=True)


@pytest.fixture
def env(tmp_path):
    return {
        **os.environ,
        'ROS_DOMAIN_ID': str(domain(27)),
        'TACTILE_RUNS_DIR': str(tmp_path / 'runs'),
    }


def test_up_restarts_a_killed_controller_and_down_restarts_nothing(env, tmp_path):
    """Issue 23: the simulated controller killed with SIGKILL came back by itself, the bridge
    reconnected and taps went on; status.sh names the restart; down.sh stops it for good."""
    params = graph_params_on_a_free_port(tmp_path, models=tmp_path / 'no-models')
    up = run(
        ['bash', str(ROOT / 'tactile_ws/up.sh'), '--sim', '--timeout', '120', '--params', params],
        env,
        timeout=240,
    )
    pids = started_pids(up.stdout)
    current = tmp_path / 'runs' / 'current'
    try:
        killed = pids['sim_controller']
        os.kill(killed, signal.SIGKILL)
        wait_for(
            lambda: (
                state(current, 'sim_controller').get('restarts') == 1
                and state(current, 'sim_controller').get('state') == 'running'
            ),
            timeout=60,
            what='the supervisor to restart sim_controller',
        )
        restarted = state(current, 'sim_controller')['pid']
        assert restarted != killed and running(restarted)
        probe = ['ros2', 'run', 'tactile_common', 'graph_probe', 'statuses', '--nodes', 'bridge']
        wait_for(
            lambda: 'OK connected to' in run(probe, env, timeout=60, check=False).stdout,
            timeout=90,
            what='the bridge to reconnect to the restarted controller',
        )
        tap = ['ros2', 'run', 'abb_rapid_bridge', 'tap', '--stimulus', '5', '--position-mm', '1']
        result = run(tap, env, timeout=120, check=False)
        assert re.search(r'tap_id \d+ succeeded', result.stdout), result.stdout + result.stderr
        status = run(['bash', str(ROOT / 'tactile_ws/status.sh')], env, timeout=60)
        assert re.search(
            rf'sim_controller: alive \(pid {restarted}\); restarts 1; '
            r'last exit: killed by SIGKILL at',
            status.stdout,
        ), status.stdout
        log = (current / 'restarts.log').read_text()
        assert f'sim_controller: pid {killed} killed by SIGKILL' in log
    finally:
        down = run(['bash', str(ROOT / 'tactile_ws/down.sh')], env, timeout=120, check=False)
    assert down.returncode == 0 and 'SIGKILL' not in down.stdout + down.stderr, down.stdout
    lines = (current / 'restarts.log').read_text()
    time.sleep(3.0)  # a supervisor still running would restart within 1 s
    assert (current / 'restarts.log').read_text() == lines
    assert not [name for name in pids if state(current, name).get('state') != 'stopped']
    for pid_file in current.glob('*.pid'):
        raise AssertionError(f'{pid_file} left behind')
    alive = [
        s['pid'] for s in map(lambda n: state(current, n), pids) if running(s.get('pid') or 0)
    ]
    assert not alive, f'still running after down.sh: {alive}'

"""tracker_node as its own process, as the bring-up starts it."""

import os
import signal
import subprocess
import sys

import pytest
from isolation import domain

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), '..', '..'))
EXE = os.path.join(ROOT, 'install', 'marker_tracker', 'lib', 'marker_tracker', 'tracker_node')


@pytest.fixture(autouse=True)
def env(monkeypatch):
    """Domain 22 for the node process and for the ``ros`` fixture (autouse: set before it)."""
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain(22)))
    return {**os.environ, 'PYTHONUNBUFFERED': '1'}


def command():
    return [EXE] if os.path.exists(EXE) else [sys.executable, '-m', 'marker_tracker.tracker_node']


def test_invalid_parameter_exits_2_with_the_reason(env):
    result = subprocess.run(
        command() + ['--ros-args', '-p', 'block_size:=30'],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    assert 'block_size must be an odd number' in result.stderr


def test_starts_publishes_status_and_stops_cleanly_on_sigint(env, ros):
    from diagnostic_msgs.msg import DiagnosticStatus
    from tactile_common.qos import STATUS_QOS

    process = subprocess.Popen(
        command() + ['--ros-args', '-r', '__node:=tracker', '-p', 'status_period_s:=0.2'],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        received = []
        ros.node('status_listener').create_subscription(
            DiagnosticStatus, '/tracker/status', received.append, STATUS_QOS
        )
        ros.wait_for(lambda: received, timeout=30.0)
        values = {kv.key: kv.value for kv in received[-1].values}
        assert values['state'] == 'no frames' and values['n_markers'] == '127'
    finally:
        process.send_signal(signal.SIGINT)
        try:
            code = process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            process.terminate()
            code = process.wait(timeout=10)
    assert code == 0, process.stderr.read()

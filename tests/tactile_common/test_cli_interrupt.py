"""Ctrl-C (and SIGTERM) on the graph's command line tools: the exit code their help states and
no traceback.

rclpy's signal handler raises nothing in Python: it shuts the context down, and the wait under
way fails (ExternalShutdownException, RCLError) or returns early. Each tool runs here waiting on
a graph that is not there (no bridge, no decision node), is signalled once its node is seen, and
must stop with 130 and its one line (``tactile_common.node_support.cli_node``).
"""

import os
import signal
import subprocess
import sys
import time

import pytest
from isolation import domain

DOMAIN_ID = domain(23)


@pytest.fixture(autouse=True)
def _domain(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(DOMAIN_ID))


TOOLS = {
    'collect': (
        ['-m', 'tactile_tools.collect', '--stimuli', '4', '--taps-per-stimulus', '2'],
        'collect',
        'keeps the taps written so far',
    ),
    'episodes': (
        ['-m', 'sequential_decision.episodes_cli', '--count', '2'],
        'episodes_cli',
        'episodes: interrupted',
    ),
    'tap': (['-m', 'abb_rapid_bridge.tap_cli', '--timeout', '120'], 'tap_cli', 'tap: interrupted'),
}


@pytest.mark.parametrize(
    ('tool', 'sig'),
    [
        ('collect', signal.SIGINT),
        ('collect', signal.SIGTERM),
        ('episodes', signal.SIGINT),
        ('tap', signal.SIGINT),
    ],
)
def test_an_interrupted_tool_exits_130_without_a_traceback(ros, tmp_path, tool, sig):
    args, node_name, said = TOOLS[tool]
    if tool == 'collect':
        args = [*args, '--out', str(tmp_path / 'set.h5'), '--server-timeout', '120']
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN_ID), PYTHONUNBUFFERED='1')
    process = subprocess.Popen(
        [sys.executable, *args],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
    )
    try:
        probe = ros.node('interrupt_probe')
        # Signalled while it waits on the graph (its node is up), not while Python imports.
        ros.wait_for(lambda: node_name in probe.get_node_names(), timeout=60)
        process.send_signal(sig)
        out, err = process.communicate(timeout=30)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == 130, out + err
    assert 'Traceback' not in err and said in err, err


def test_an_interrupted_converter_exits_130_and_keeps_its_partial(tmp_path):
    """generate_dataset (a converter without ROS): signalled once it is writing taps."""
    out = tmp_path / 'set.h5'
    process = subprocess.Popen(
        [
            sys.executable,
            '-m',
            'sim_tactip.generate_dataset',
            '--stimuli',
            '1-9',
            '--out',
            str(out),
        ],
        env=dict(os.environ, PYTHONUNBUFFERED='1', OMP_NUM_THREADS='1'),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120
        while not (tmp_path / 'set.h5.partial').exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert process.poll() is None, process.communicate()
        process.send_signal(signal.SIGINT)
        out_text, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == 130, out_text + err
    assert 'Traceback' not in err and 'keeps the taps written so far' in err, err
    assert (tmp_path / 'set.h5.partial').exists() and not out.exists()

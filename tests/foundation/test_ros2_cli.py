"""The project's ros2 verbs against a live test publisher in another process."""

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from isolation import domain

DOMAIN = str(domain(53))
ENV = {**os.environ, 'ROS_DOMAIN_ID': DOMAIN}


def ros2(*args, timeout=30, check=True):
    result = subprocess.run(
        ['ros2', *args], env=ENV, capture_output=True, text=True, timeout=timeout
    )
    if check:
        assert result.returncode == 0, (
            f'ros2 {" ".join(args)} failed:\n{result.stdout}\n{result.stderr}'
        )
    return result


def retry(function, attempts=4):
    """Discovery on a loaded machine can miss a node in one spin window; ask again."""
    for attempt in range(attempts):
        try:
            return function()
        except AssertionError:
            if attempt == attempts - 1:
                raise
            time.sleep(0.5)


@pytest.fixture(scope='module')
def publisher():
    assert shutil.which('ros2', path=ENV['PATH']).endswith('tactile_ws/bin/ros2')
    process = subprocess.Popen(
        [sys.executable, str(Path(__file__).with_name('sample_publisher.py'))], env=ENV
    )
    time.sleep(1.0)
    yield process
    process.send_signal(signal.SIGINT)
    assert process.wait(timeout=15) == 0


def test_topic_list_with_types(publisher):
    lines = ros2('topic', 'list', '-t').stdout.splitlines()
    assert '/tactip/prediction [tactile_msgs/msg/TactilePrediction]' in lines


def test_echo_once_prints_a_nested_prediction(publisher):
    out = ros2('topic', 'echo', '/tactip/prediction', '--once').stdout
    assert out.endswith('---\n')
    message = yaml.safe_load(out.split('---\n')[0])
    assert message['header']['frame_id'] == 'tactip'
    assert isinstance(message['header']['stamp']['sec'], int)
    position = message['estimates'][0]
    assert position['name'] == 'position' and position['unit'] == 'm'
    assert position['mixture']['weights'] == [0.7, 0.3]
    assert position['mixture']['means'] == [0.001, -0.012]
    assert message['estimates'][1]['mixture']['sigmas'] == [0.02]


def test_echo_field_and_no_arr(publisher):
    estimates = yaml.safe_load(
        ros2('topic', 'echo', '/tactip/prediction', '--once', '--field', 'estimates').stdout.split(
            '---\n'
        )[0]
    )
    assert [e['name'] for e in estimates] == ['position', 'orientation']
    stamp = yaml.safe_load(
        ros2(
            'topic', 'echo', '/tactip/prediction', '--once', '--field', 'header.stamp'
        ).stdout.split('---\n')[0]
    )
    assert set(stamp) == {'sec', 'nanosec'}
    out = ros2('topic', 'echo', '/tactip/prediction', '--once', '--no-arr').stdout
    assert '<sequence length: 2>' in out
    bad = ros2('topic', 'echo', '/tactip/prediction', '--once', '--field', 'nope', check=False)
    assert bad.returncode == 1 and "'nope' is not a field" in bad.stderr


def test_topic_hz_measures_the_publishing_rate(publisher):
    process = subprocess.Popen(
        ['ros2', 'topic', 'hz', '/tactip/prediction'], env=ENV, stdout=subprocess.PIPE, text=True
    )
    time.sleep(4.0)
    process.send_signal(signal.SIGINT)
    out, _ = process.communicate(timeout=15)
    rates = [float(r) for r in re.findall(r'average rate: ([0-9.]+)', out)]
    assert rates, out
    assert 10.0 < rates[-1] < 30.0, out  # the publisher runs at 20 Hz
    assert re.search(r'min: [0-9.]+s max: [0-9.]+s std dev: [0-9.]+s window: \d+', out)


def test_topic_info(publisher):
    out = ros2('topic', 'info', '/tactip/prediction', '-v').stdout
    assert 'Type: tactile_msgs/msg/TactilePrediction' in out
    assert 'Publisher count: 1' in out
    assert 'Node name: sample_publisher' in out
    assert 'Reliability: RELIABLE' in out


def test_node_list(publisher):
    assert '/sample_publisher' in ros2('node', 'list').stdout.splitlines()


def test_param_list_get_and_set_change_the_live_node(publisher):
    names = [
        line.strip() for line in ros2('param', 'list', '/sample_publisher').stdout.splitlines()
    ]
    assert {'model_id', 'rate_hz', 'use_sim_time'} <= set(names)
    assert (
        ros2('param', 'get', '/sample_publisher', 'rate_hz').stdout.strip()
        == 'Double value is: 20.0'
    )
    assert (
        ros2('param', 'set', '/sample_publisher', 'model_id', 'mdn5-retrained').stdout.strip()
        == 'Set parameter successful'
    )
    assert (
        ros2('param', 'get', 'sample_publisher', 'model_id').stdout.strip()
        == 'String value is: mdn5-retrained'
    )

    def published_model_id():
        out = ros2('topic', 'echo', '/tactip/prediction', '--once', '--field', 'model_id').stdout
        assert out.split('\n')[0] == 'mdn5-retrained', out

    retry(published_model_id)
    missing = ros2('param', 'get', '/sample_publisher', 'no_such_parameter', check=False)
    assert missing.returncode == 1 and 'Parameter not set' in missing.stdout


def test_param_describe_shows_constraints_and_read_only_set_fails(publisher):
    out = ros2('param', 'describe', '/sample_publisher', 'rate_hz', 'model_id').stdout
    assert out.splitlines() == [
        'Parameter name: rate_hz',
        '  Type: double',
        '  Description: publishing rate in Hz [read-only: fixed at start]',
        '  Constraints:',
        '    Read only: true',
        '    Min value: 0.1',
        '    Max value: 1000.0',
        'Parameter name: model_id',
        '  Type: string',
        '  Description: model id written into each message',
    ]
    refused = ros2('param', 'set', '/sample_publisher', 'rate_hz', '5.0', check=False)
    assert refused.returncode == 1
    assert refused.stdout.strip() == (
        'Setting parameter failed: Trying to set a read-only parameter: rate_hz.'
    )
    missing = ros2('param', 'describe', '/sample_publisher', 'nope', check=False)
    assert missing.returncode == 1 and 'Parameter not set: nope' in missing.stdout


def test_param_on_a_missing_node_fails_clearly():
    result = ros2('param', 'list', '/no_such_node', '--spin-time', '2', check=False, timeout=60)
    assert result.returncode == 1
    assert "Node '/no_such_node' not found after 2 s of discovery" in result.stderr


def test_topic_info_on_a_missing_topic_fails_clearly():
    result = ros2('topic', 'info', '/no/such/topic', '--spin-time', '2', check=False)
    assert result.returncode == 1
    assert "Unknown topic '/no/such/topic'" in result.stderr


def test_interface_show_expands_nested_types():
    out = ros2('interface', 'show', 'tactile_msgs/msg/TactilePrediction').stdout
    assert 'QuantityEstimate[] estimates' in out
    assert '\tGaussianMixture mixture' in out
    assert '\t\tfloat64[] weights' in out
    assert '\tbuiltin_interfaces/Time stamp' in out
    goal = ros2('interface', 'show', 'tactile_msgs/action/Tap').stdout
    assert 'float64 approach_height' in goal and 'uint8 phase' in goal
    bad = ros2('interface', 'show', 'tactile_msgs/msg/Nope', check=False)
    assert bad.returncode == 1 and 'Could not find' in bad.stderr


def test_run_executes_a_package_executable():
    out = ros2('run', 'tactile_common', 'graph_probe', '--help').stdout
    assert 'graph_probe' in out
    missing = ros2('run', 'tactile_common', 'nope', check=False)
    assert missing.returncode == 1 and 'graph_probe' in missing.stderr
    unknown = ros2('run', 'no_such_package', 'x', check=False)
    assert unknown.returncode == 1 and "Package 'no_such_package' not found" in unknown.stderr


def test_unknown_verb_says_what_this_cli_has():
    result = ros2('bag', 'play', 'x.mcap', check=False)
    assert result.returncode == 2
    assert 'minimal built-in ros2 CLI' in result.stderr
    for verb in ('run', 'topic', 'node', 'param', 'interface'):
        assert verb in result.stderr

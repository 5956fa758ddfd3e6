"""The project's ros2 verbs see nodes and topics started just before, every time.

Each run is a new process with a new DDS participant, as when a user types the
command; a fixed discovery wait missed a node started seconds earlier in most
runs (issue 19). The publisher runs in its own process on a private domain.
"""

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from isolation import domain
from tactile_common.cli import bound_udp_ports, discovery_ports, local_participant_count

DOMAIN = domain(54)
ENV = {**os.environ, 'ROS_DOMAIN_ID': str(DOMAIN)}
PUBLISHER = Path(__file__).with_name('sample_publisher.py')
RUNS = 20


def ros2(*args):
    return subprocess.run(['ros2', *args], env=ENV, capture_output=True, text=True, timeout=60)


def start_publisher(*argv):
    return subprocess.Popen([sys.executable, str(PUBLISHER), *argv], env=ENV)


def stop(process):
    process.send_signal(signal.SIGINT)
    assert process.wait(timeout=15) == 0


@pytest.fixture(scope='module')
def publisher():
    """A publisher node started 2 s before the first run."""
    process = start_publisher()
    time.sleep(2.0)
    yield process
    stop(process)


def repeat(args, expected):
    """How many of RUNS fresh ``ros2 ARGS`` processes print the line ``expected``."""
    hits = 0
    for _ in range(RUNS):
        result = ros2(*args)
        assert result.returncode == 0, result.stderr
        hits += expected in result.stdout.splitlines()
    return hits


def test_node_list_sees_the_node_in_every_run(publisher):
    assert repeat(['node', 'list'], '/sample_publisher') == RUNS


def test_topic_list_sees_the_topic_in_every_run(publisher):
    expected = '/tactip/prediction [tactile_msgs/msg/TactilePrediction]'
    assert repeat(['topic', 'list', '-t'], expected) == RUNS


@pytest.mark.parametrize('round_', range(2))
def test_topic_info_and_param_get_on_a_node_started_just_before(round_):
    name, topic = f'fresh_publisher_{round_}', f'/fresh/prediction_{round_}'
    process = start_publisher(topic, '--ros-args', '-r', f'__node:={name}')
    try:
        time.sleep(2.0)
        info = ros2('topic', 'info', topic, '-v')
        assert info.returncode == 0, info.stderr
        assert 'Publisher count: 1' in info.stdout
        assert f'Node name: {name}' in info.stdout
        got = ros2('param', 'get', f'/{name}', 'rate_hz')
        assert got.returncode == 0, got.stderr
        assert got.stdout.strip() == 'Double value is: 20.0'
    finally:
        stop(process)


def test_a_participant_that_never_answers_bounds_the_wait_and_is_reported(publisher):
    """A socket on a participant's discovery port stands for one that never answers: the
    verb waits for it no longer than --spin-time and says the answer may be incomplete."""
    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    silent.bind(('127.0.0.1', discovery_ports(DOMAIN)[100]))
    try:
        result = ros2('node', 'list', '--spin-time', '2')
    finally:
        silent.close()
    assert result.returncode == 0
    assert '/sample_publisher' in result.stdout.splitlines()
    assert 'discovery had not settled after 2 s' in result.stderr
    assert '(1 of the 2 other participants on this host answered)' in result.stderr


def test_discovery_ports_follow_the_rtps_port_mapping():
    ports = discovery_ports(0)
    assert ports[:3] == [7410, 7412, 7414]
    assert len(ports) == 120 and ports[-1] < 7400 + 250  # below domain 1's ports
    assert discovery_ports(232)[0] == 7400 + 250 * 232 + 10
    assert all(port <= 65535 for port in discovery_ports(232))


def test_bound_udp_ports_reads_the_kernel_table(tmp_path):
    table = tmp_path / 'udp'
    table.write_text(
        '   sl  local_address rem_address   st tx_queue rx_queue tr tm->when retrnsmt   uid\n'
        '   12: 00000000:1CF2 00000000:0000 07 00000000:00000000 00:00000000 00000000     0\n'
        '   40: 0100007F:E5A1 00000000:0000 07 00000000:00000000 00:00000000 00000000     0\n'
    )
    assert bound_udp_ports(str(table)) == {0x1CF2, 0xE5A1}
    assert bound_udp_ports(str(tmp_path / 'missing')) is None


def test_local_participant_count_counts_bound_discovery_ports():
    quiet = domain(55)  # no participant of this run uses it; others may, so count the change
    before = local_participant_count(quiet)
    free = [port for port in discovery_ports(quiet)[100:] if port not in bound_udp_ports()]
    held = []
    try:
        for port in free[:2]:
            held.append(socket.socket(socket.AF_INET, socket.SOCK_DGRAM))
            held[-1].bind(('127.0.0.1', port))
        assert local_participant_count(quiet) == before + 2
    finally:
        for sock in held:
            sock.close()
    assert local_participant_count(quiet) == before

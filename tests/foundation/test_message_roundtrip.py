"""Every tactile_msgs type crosses a process boundary and comes back field for field."""

import os
import random
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from isolation import domain

from .message_fill import fill

TYPES = [
    'tactile_msgs/msg/TapEvent',
    'tactile_msgs/msg/MarkerFrame',
    'tactile_msgs/msg/TapObservation',
    'tactile_msgs/msg/GaussianMixture',
    'tactile_msgs/msg/QuantityEstimate',
    'tactile_msgs/msg/TactilePrediction',
    'tactile_msgs/msg/Decision',
    'tactile_msgs/srv/MoveTo_Request',
    'tactile_msgs/srv/MoveTo_Response',
    'tactile_msgs/srv/StartEpisodes_Request',
    'tactile_msgs/srv/StartEpisodes_Response',
    'tactile_msgs/action/Tap_Goal',
    'tactile_msgs/action/Tap_Result',
    'tactile_msgs/action/Tap_Feedback',
]
DOMAIN = str(domain(52))


def test_every_message_type_is_covered():
    """The list above names every interface tactile_msgs defines (a new one must join it)."""
    share = Path(__import__('ament_index_python').get_package_share_directory('tactile_msgs'))
    defined = {f'tactile_msgs/msg/{p.stem}' for p in (share / 'msg').glob('*.msg')}
    defined |= {
        f'tactile_msgs/srv/{p.stem}_{part}'
        for p in (share / 'srv').glob('*.srv')
        for part in ('Request', 'Response')
    }
    defined |= {
        f'tactile_msgs/action/{p.stem}_{part}'
        for p in (share / 'action').glob('*.action')
        for part in ('Goal', 'Result', 'Feedback')
    }
    assert defined == set(TYPES)


@pytest.fixture(autouse=True)
def _private_domain(monkeypatch):
    """Before the ``ros`` fixture reads it: keep this module's graph apart from other tests'."""
    monkeypatch.setenv('ROS_DOMAIN_ID', DOMAIN)


@pytest.fixture
def echo_process():
    argv = []
    for type_name in TYPES:
        argv += [type_name, '/roundtrip/' + type_name.split('/')[-1].lower()]
    process = subprocess.Popen(
        [sys.executable, str(Path(__file__).with_name('echo_node.py')), *argv],
        env=dict(os.environ),
    )
    yield process
    process.send_signal(signal.SIGINT)
    assert process.wait(timeout=15) == 0


def test_every_type_round_trips_across_processes(ros, echo_process):
    from tactile_common.interfaces import import_type
    from tactile_common.qos import EVENT_QOS

    node = ros.node('roundtrip_tester')
    rng = random.Random(7)
    sent, received, publishers = {}, {}, {}
    for type_name in TYPES:
        topic = '/roundtrip/' + type_name.split('/')[-1].lower()
        msg_class = import_type(type_name)
        sent[type_name] = fill(msg_class(), rng)
        publishers[type_name] = node.create_publisher(msg_class, topic, EVENT_QOS)
        node.create_subscription(
            msg_class,
            topic + '/echo',
            lambda msg, t=type_name: received.setdefault(t, msg),
            EVENT_QOS,
        )

    def all_back():
        for type_name, publisher in publishers.items():
            if type_name not in received:
                publisher.publish(sent[type_name])
        return len(received) == len(TYPES)

    ros.wait_for(all_back, timeout=30, period=0.2)
    for type_name in TYPES:
        assert received[type_name] == sent[type_name], type_name

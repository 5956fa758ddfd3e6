"""record as a process (Ctrl-C and SIGTERM), then camera_node replaying the file: the same images
and taps."""

import os
import signal
import subprocess
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from driver_helpers import synthetic_frame
from isolation import domain
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image
from std_msgs.msg import Header
from tactile_common.conversions import ns_to_stamp
from tactile_common.image_conversion import numpy_to_image
from tactile_common.qos import EVENT_QOS, STATUS_QOS
from tactip_driver.camera_node import CameraNode
from tactip_driver.mcap_io import McapRecording, decode

from tactile_msgs.msg import TapEvent

DOMAIN = str(domain(44))
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
RECORD = os.path.join(ROOT, 'install', 'tactip_driver', 'lib', 'tactip_driver', 'record')
RELIABLE_IMAGES = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE
)
BEST_EFFORT_DEEP = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=200, reliability=ReliabilityPolicy.BEST_EFFORT
)


@pytest.fixture(autouse=True)
def _domain(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', DOMAIN)


class RecorderProcess:
    def __init__(self, output, topics):
        env = dict(os.environ, ROS_DOMAIN_ID=DOMAIN)
        self.process = subprocess.Popen(
            [RECORD, '-o', str(output), *topics],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )

    def stop(self, sig=signal.SIGINT, timeout=20):
        if self.process.poll() is None:
            self.process.send_signal(sig)
        try:
            output, _ = self.process.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.process.terminate()
            output, _ = self.process.communicate(timeout=10)
        return self.process.returncode, output


@pytest.fixture
def recorder_process():
    started = []

    def start(output, topics):
        started.append(RecorderProcess(output, topics))
        return started[-1]

    yield start
    for recorder in started:
        recorder.stop(signal.SIGTERM)


def recorder_counts(statuses):
    if not statuses:
        return {}
    return {
        kv.key[len('messages.') :]: int(kv.value)
        for kv in statuses[-1].values
        if kv.key.startswith('messages.')
    }


def stamp_ns(stamp):
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def test_record_then_replay_gives_the_same_images_and_taps(ros, recorder_process, tmp_path):
    path = tmp_path / 'run.mcap'
    recorder = recorder_process(path, ['/tactip/image_raw', '/robot/tap_event'])
    talker = ros.node('rig')
    image_pub = talker.create_publisher(Image, '/tactip/image_raw', RELIABLE_IMAGES)
    event_pub = talker.create_publisher(TapEvent, '/robot/tap_event', EVENT_QOS)
    statuses = []
    talker.create_subscription(DiagnosticStatus, '/recorder/status', statuses.append, STATUS_QOS)
    ros.wait_for(
        lambda: image_pub.get_subscription_count() and event_pub.get_subscription_count(),
        timeout=30,
    )
    start = talker.get_clock().now().nanoseconds
    for index in range(24):
        stamp = ns_to_stamp(start + index * 40_000_000)
        image_pub.publish(numpy_to_image(synthetic_frame(index), 'mono8', stamp, 'tactip_camera'))
        if index % 8 == 4:
            event_pub.publish(
                TapEvent(
                    header=Header(stamp=stamp, frame_id='work'),
                    tap_id=index // 8 + 1,
                    phase=TapEvent.AT_DEPTH,
                )
            )
        time.sleep(0.04)
    ros.wait_for(
        lambda: recorder_counts(statuses) == {'/tactip/image_raw': 24, '/robot/tap_event': 3},
        timeout=20,
    )
    code, output = recorder.stop(signal.SIGINT)
    assert code == 0, output
    assert (
        'wrote 27 messages' in output
        and path.exists()
        and not os.path.exists(str(path) + '.partial')
    )

    recording = McapRecording(str(path))
    assert recording.complete
    recorded = list(recording.messages())
    recorded_images = [decode(m) for m in recorded if m.topic == '/tactip/image_raw']
    assert [bytes(msg.data) for msg in recorded_images] == [
        synthetic_frame(i).tobytes() for i in range(24)
    ]

    # Replay at the recorded rate through the camera node, the taps alongside.
    listener = ros.node('replay_listener')
    images, events = [], []
    listener.create_subscription(Image, '/tactip/image_raw', images.append, BEST_EFFORT_DEEP)
    listener.create_subscription(TapEvent, '/robot/tap_event', events.append, EVENT_QOS)
    time.sleep(0.5)
    overrides = [
        Parameter('source', value=str(path)),
        Parameter('replay_topics', value=['/robot/tap_event']),
    ]
    began = time.monotonic()
    node = ros.add(CameraNode(context=ros.context, parameter_overrides=overrides))
    ros.wait_for(lambda: node.capture.status()['state'] == 'finished', timeout=30)
    elapsed = time.monotonic() - began
    ros.wait_for(lambda: len(images) >= 24 and len(events) >= 3, timeout=5)
    assert [bytes(msg.data) for msg in images] == [synthetic_frame(i).tobytes() for i in range(24)]
    assert [stamp_ns(msg.header.stamp) for msg in images] == [
        start + i * 40_000_000 for i in range(24)
    ]
    assert [(msg.tap_id, msg.phase) for msg in events] == [(1, 1), (2, 1), (3, 1)]
    assert [stamp_ns(msg.header.stamp) for msg in events] == [
        start + i * 40_000_000 for i in (4, 12, 20)
    ]
    # At the recorded rate: the replay takes at least the recorded span.
    span = (recorded[-1].log_time_ns - recorded[0].log_time_ns) / 1e9
    assert elapsed >= span * 0.95
    assert node.capture.status()['passthrough'] == 3


def test_sigterm_also_closes_the_file_cleanly(ros, recorder_process, tmp_path):
    path = tmp_path / 'term.mcap'
    recorder = recorder_process(path, ['/robot/tap_event'])
    talker = ros.node('rig2')
    event_pub = talker.create_publisher(TapEvent, '/robot/tap_event', EVENT_QOS)
    statuses = []
    talker.create_subscription(DiagnosticStatus, '/recorder/status', statuses.append, STATUS_QOS)
    ros.wait_for(lambda: event_pub.get_subscription_count(), timeout=30)
    for tap_id in range(1, 6):
        event_pub.publish(TapEvent(tap_id=tap_id, phase=TapEvent.DONE))
    ros.wait_for(lambda: recorder_counts(statuses).get('/robot/tap_event') == 5, timeout=20)
    code, output = recorder.stop(signal.SIGTERM)
    assert code == 0, output
    recording = McapRecording(str(path))
    assert recording.complete
    assert [decode(m).tap_id for m in recording.messages()] == [1, 2, 3, 4, 5]


def test_record_refuses_to_overwrite(tmp_path):
    path = tmp_path / 'exists.mcap'
    path.write_bytes(b'keep me')
    result = subprocess.run(
        [RECORD, '-o', str(path)],
        env=dict(os.environ, ROS_DOMAIN_ID=DOMAIN),
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert result.returncode == 2 and 'already exists' in result.stderr
    assert path.read_bytes() == b'keep me'


def test_replay_with_stamps_moved_to_now_keeps_images_and_taps_in_step(ros, tmp_path):
    from rclpy.serialization import serialize_message
    from tactip_driver.mcap_io import McapRecorder

    path = tmp_path / 'old.mcap'
    recorded_start = 1_600_000_000 * 10**9  # a session from 2020
    with McapRecorder(str(path)) as recorder:
        recorder.add_topic('/tactip/image_raw', 'sensor_msgs/msg/Image')
        recorder.add_topic('/robot/tap_event', 'tactile_msgs/msg/TapEvent')
        for index in range(10):
            stamp = recorded_start + index * 30_000_000
            image = numpy_to_image(
                synthetic_frame(index), 'mono8', ns_to_stamp(stamp), 'tactip_camera'
            )
            recorder.write('/tactip/image_raw', serialize_message(image), stamp + 2_000_000)
            if index == 5:
                event = TapEvent(
                    header=Header(stamp=ns_to_stamp(stamp + 1_000_000)),
                    tap_id=9,
                    phase=TapEvent.AT_DEPTH,
                )
                recorder.write('/robot/tap_event', serialize_message(event), stamp + 3_000_000)
    listener = ros.node('now_listener')
    images, events = [], []
    listener.create_subscription(Image, '/tactip/image_raw', images.append, BEST_EFFORT_DEEP)
    listener.create_subscription(TapEvent, '/robot/tap_event', events.append, EVENT_QOS)
    time.sleep(0.5)
    overrides = [
        Parameter('source', value=str(path)),
        Parameter('replay_topics', value=['/robot/tap_event']),
        Parameter('replay_stamps', value='now'),
    ]
    node = ros.add(CameraNode(context=ros.context, parameter_overrides=overrides))
    ros.wait_for(lambda: len(images) >= 10 and len(events) >= 1, timeout=20)
    now = node.get_clock().now().nanoseconds
    stamps = np.array([stamp_ns(msg.header.stamp) for msg in images])
    assert np.all(np.abs(now - stamps) < 60e9)  # moved to the present
    assert np.all(np.diff(stamps) > 0)
    # The tap event still falls between images 5 and 6, as recorded.
    assert stamps[5] < stamp_ns(events[0].header.stamp) < stamps[6]

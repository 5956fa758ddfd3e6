"""camera_node in a private context: frames, stamps and rate from a real video decode, status,
failures."""

import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from driver_helpers import frame_index
from isolation import domain
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image
from tactile_common.image_conversion import image_to_numpy
from tactile_common.qos import STATUS_QOS
from tactip_driver.camera_node import CameraNode
from test_driver_capture import FlakyCamera

DEEP_SENSOR_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=200, reliability=ReliabilityPolicy.BEST_EFFORT
)


@pytest.fixture(autouse=True)
def _domain(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain(43)))


def make_node(ros, params, source_object=None):
    overrides = [Parameter(name, value=value) for name, value in params.items()]
    return ros.add(
        CameraNode(source=source_object, context=ros.context, parameter_overrides=overrides)
    )


def listen(ros, topic, msg_type, qos):
    received = []
    ros.node(f'listener_{abs(hash(topic)) % 10**6}').create_subscription(
        msg_type, topic, lambda msg: received.append((time.monotonic(), msg)), qos
    )
    return received


def status_of(msg):
    return {kv.key: kv.value for kv in msg.values}


def test_video_frames_are_published_in_order_stamped_at_the_file_rate(ros, video_file):
    images = listen(ros, '/tactip/image_raw', Image, DEEP_SENSOR_QOS)
    statuses = listen(ros, '/camera/status', DiagnosticStatus, STATUS_QOS)
    time.sleep(0.5)  # let the listener be discovered before the first frame goes out
    node = make_node(
        ros, {'source': str(video_file), 'frame_id': 'tactip_cam', 'status_period_s': 0.2}
    )
    ros.wait_for(lambda: node.capture.status()['state'] == 'finished', timeout=30)
    ros.wait_for(lambda: len(images) >= 30, timeout=5)
    msgs = [msg for _, msg in images]
    assert [frame_index(image_to_numpy(msg)) for msg in msgs] == list(range(30))
    assert all(msg.encoding == 'mono8' and (msg.height, msg.width) == (480, 640) for msg in msgs)
    assert all(msg.header.frame_id == 'tactip_cam' for msg in msgs)
    stamps = np.array([msg.header.stamp.sec * 1e9 + msg.header.stamp.nanosec for msg in msgs])
    # Capture-time stamps from the paced reader: 29 intervals of 1/20 s at least.
    assert np.all(np.diff(stamps) > 0) and (stamps[-1] - stamps[0]) / 1e9 >= 29 / 20.0 * 0.98
    now = node.get_clock().now().nanoseconds
    assert 0 < now - stamps[-1] < 60e9
    ros.wait_for(
        lambda: any(status_of(msg)['state'] == 'finished' for _, msg in statuses), timeout=5
    )
    final = next(
        status_of(msg) for _, msg in reversed(statuses) if status_of(msg)['state'] == 'finished'
    )
    assert final['frames'] == '30' and final['read_failures'] == '0'
    assert any(float(status_of(msg)['fps']) > 0 for _, msg in statuses)


def test_bgr8_from_an_image_folder(ros, image_folder):
    images = listen(ros, '/tactip/image_raw', Image, DEEP_SENSOR_QOS)
    time.sleep(0.5)
    node = make_node(ros, {'source': str(image_folder), 'encoding': 'bgr8', 'frame_rate': 50.0})
    ros.wait_for(lambda: node.capture.status()['state'] == 'finished', timeout=30)
    ros.wait_for(lambda: len(images) >= 12, timeout=5)
    assert [msg.encoding for _, msg in images] == ['bgr8'] * 12
    assert [frame_index(image_to_numpy(msg)) for _, msg in images] == list(range(12))


def test_a_failing_camera_shows_in_status_and_frames_resume(ros):
    statuses = listen(ros, '/camera/status', DiagnosticStatus, STATUS_QOS)
    images = listen(ros, '/tactip/image_raw', Image, DEEP_SENSOR_QOS)
    camera = FlakyCamera(fail_after=5, failed_opens=3, fps=50.0)
    node = make_node(
        ros,
        {
            'drop_frames': 0,
            'retry_initial_s': 0.3,
            'retry_max_s': 0.6,
            'status_period_s': 0.1,
            'width': 0,
            'height': 0,
        },
        camera,
    )
    ros.wait_for(
        lambda: any(msg.level == DiagnosticStatus.ERROR for _, msg in statuses), timeout=20
    )
    failing = next(msg for _, msg in statuses if msg.level == DiagnosticStatus.ERROR)
    assert failing.message.startswith('reconnecting') and 'unplugged' in failing.message
    ros.wait_for(lambda: node.capture.status()['reconnects'] == 1, timeout=20)
    before = len(images)
    ros.wait_for(lambda: len(images) > before + 3, timeout=20)
    ros.wait_for(
        lambda: any(
            msg.level == DiagnosticStatus.OK and status_of(msg)['reconnects'] == '1'
            for _, msg in statuses
        ),
        timeout=5,
    )
    recovered = status_of(statuses[-1][1])
    assert recovered['state'] == 'running' and recovered['read_failures'] == '1'
    assert 'unplugged' in recovered['last_error']


def test_an_unopenable_source_fails_at_start_naming_it(ros):
    with pytest.raises(ValueError, match='/dev/video93.*does not exist'):
        CameraNode(
            context=ros.context, parameter_overrides=[Parameter('source', value='/dev/video93')]
        )


@pytest.mark.parametrize(
    'name,value,needle',
    [
        ('encoding', 'rgb8', 'encoding'),
        ('replay_stamps', 'later', 'replay_stamps'),
        ('at_end', 'rewind', 'at_end'),
        ('frame_rate', 0.0, 'frame_rate'),
        ('exposure', -3.0, 'exposure'),
    ],
)
def test_invalid_parameters_are_refused(ros, video_file, name, value, needle):
    overrides = [Parameter('source', value=str(video_file)), Parameter(name, value=value)]
    with pytest.raises(ValueError, match=needle):
        CameraNode(context=ros.context, parameter_overrides=overrides)


def test_every_camera_parameter_is_live_or_read_only(ros, image_folder):
    """frame_id takes effect at the next frame; the source and capture settings are read-only
    (reopening a camera would drop frames mid-run)."""
    from param_truth import check_parameters

    images = listen(ros, '/tactip/image_raw', Image, DEEP_SENSOR_QOS)
    node = make_node(ros, {'source': str(image_folder), 'frame_rate': 50.0, 'at_end': 'loop'})
    check_parameters(node, {'frame_id': ('left_tip', lambda: node.params.frame_id)})
    seen = len(images)
    ros.wait_for(lambda: len(images) >= seen + 2, timeout=10)
    assert images[-1][1].header.frame_id == 'left_tip'

"""sim_camera: images and ground truth at the simulated pose, pose handling, clean exit."""

import math
import os
import signal
import subprocess

import numpy as np
import pytest
from isolation import domain
from rclpy.parameter import Parameter

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), '..', '..'))
EXE = os.path.join(REPO, 'install', 'sim_tactip', 'lib', 'sim_tactip', 'sim_camera')


@pytest.fixture(autouse=True)
def _domain(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain(11)))


def pose_msg(x, y, z, yaw, frame='work'):
    from geometry_msgs.msg import PoseStamped

    msg = PoseStamped()
    msg.header.frame_id = frame
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = x, y, z
    msg.pose.orientation.z, msg.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
    return msg


def test_camera_publishes_frames_and_follows_the_pose(ros):
    from diagnostic_msgs.msg import DiagnosticStatus
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import Image
    from sim_tactip.camera_node import SimCameraNode
    from tactile_common.image_conversion import image_to_numpy
    from tactile_common.qos import SENSOR_QOS, STATUS_QOS

    from tactile_msgs.msg import MarkerFrame

    camera = ros.add(
        SimCameraNode(
            context=ros.context,
            parameter_overrides=[
                Parameter('rate_hz', value=20.0),
                Parameter('noise', value=False),
            ],
        )
    )
    helper = ros.node('sim_camera_test_helper')
    images, markers, statuses = [], [], []
    helper.create_subscription(Image, '/tactip/image_raw', images.append, SENSOR_QOS)
    helper.create_subscription(MarkerFrame, '/tactip/sim/markers', markers.append, SENSOR_QOS)
    helper.create_subscription(DiagnosticStatus, '/sim_camera/status', statuses.append, STATUS_QOS)
    poses = helper.create_publisher(PoseStamped, '/sim/sensor_pose', 10)

    ros.wait_for(lambda: images and markers, timeout=20)
    image = images[-1]
    assert (image.encoding, image.height, image.width) == ('mono8', 480, 640)
    assert image.header.frame_id == 'tactip_camera'
    assert image.header.stamp.sec > 0
    first = markers[-1]
    assert first.n_markers == 127 and len(first.positions) == 254 and all(first.tracked)
    assert np.abs(first.displacement).max() < 1e-6, 'initial pose is above the plate'

    # Matching image and ground truth (same stamp): the markers are on bright pixels.
    stamps = {(m.header.stamp.sec, m.header.stamp.nanosec): m for m in markers}
    pair = next(
        i for i in reversed(images) if (i.header.stamp.sec, i.header.stamp.nanosec) in stamps
    )
    truth = np.asarray(stamps[(pair.header.stamp.sec, pair.header.stamp.nanosec)].positions)
    pixels = image_to_numpy(pair)
    u, v = np.round(truth.reshape(-1, 2)).astype(int).T
    assert np.all(pixels[v, u] > 120)

    # The controller moves the tip 4 mm into stimulus 5: the markers move.
    def pressed():
        poses.publish(pose_msg(0.001, 0.0, 0.006, 0.3))
        return markers and np.abs(markers[-1].displacement).max() > 5.0

    ros.wait_for(pressed, timeout=20)

    # A pose in another frame is rejected, counted and the pose kept.
    def rejected():
        poses.publish(pose_msg(0.1, 0.0, 0.03, 0.0, frame='map'))
        return any(any(kv.key == 'rejected.wrong_frame' for kv in s.values) for s in statuses)

    ros.wait_for(rejected, timeout=20)
    assert camera.sim.pose[0] == pytest.approx(0.001)
    status = statuses[-1]
    values = {kv.key: kv.value for kv in status.values}
    assert values['contact'] == 'True' and values['pose_source'] == 'controller'
    assert status.level == DiagnosticStatus.WARN


@pytest.mark.parametrize(
    'name, value',
    [
        ('rate_hz', -1.0),
        ('initial_pose', [0.0, 0.0]),
        ('marker_noise_px', 50.0),
        ('scene_file', '/nonexistent/scene.yaml'),
    ],
)
def test_invalid_parameters_are_refused(ros, name, value):
    from sim_tactip.camera_node import SimCameraNode

    with pytest.raises(ValueError):
        SimCameraNode(context=ros.context, parameter_overrides=[Parameter(name, value=value)])


def test_executable_runs_and_stops_cleanly_on_sigint(ros):
    from sensor_msgs.msg import Image
    from tactile_common.qos import SENSOR_QOS

    env = dict(os.environ, ROS_DOMAIN_ID=str(domain(11)), PYTHONUNBUFFERED='1')
    process = subprocess.Popen(
        [EXE, '--ros-args', '-p', 'rate_hz:=10.0'],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        images = []
        ros.node('sim_camera_exe_probe').create_subscription(
            Image, '/tactip/image_raw', images.append, SENSOR_QOS
        )
        ros.wait_for(lambda: images, timeout=30)
    finally:
        process.send_signal(signal.SIGINT)
        try:
            output, _ = process.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            process.terminate()
            output, _ = process.communicate(timeout=10)
    assert process.returncode == 0, output
    assert 'Traceback' not in output, output


def test_every_sim_camera_parameter_is_live_or_read_only(ros):
    """Rate, marker noise and frame_id take effect at once (seen in the frames); the rest is
    read-only."""
    from param_truth import check_parameters
    from sensor_msgs.msg import Image
    from sim_tactip.camera_node import SimCameraNode
    from tactile_common.qos import SENSOR_QOS

    camera = ros.add(SimCameraNode(context=ros.context))
    live = {
        'rate_hz': (20.0, lambda: 1e9 / camera._frame_timer.timer_period_ns),
        'marker_noise_px': (0.5, lambda: camera.sim.noise.marker_sigma_px),
        'noise': (False, lambda: camera.sim.noise.marker_sigma_px > 0),
        'frame_id': ('left_tip', lambda: camera.frame_id),
    }
    check_parameters(camera, live)
    images = []
    helper = ros.node('sim_camera_param_helper')
    helper.create_subscription(Image, '/tactip/image_raw', images.append, SENSOR_QOS)
    ros.wait_for(lambda: len(images) >= 2, timeout=20)
    assert images[-1].header.frame_id == 'left_tip'

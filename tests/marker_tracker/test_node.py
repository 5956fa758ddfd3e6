"""tracker_node in a private rclpy context: frames + a tap event in, TapObservation out."""

import numpy as np
import pytest
from isolation import domain
from marker_tracker.synthetic import dome_positions, render

N = 127
REFERENCE = dome_positions(N, (320.0, 240.0), spacing=30.0, dome_radius=200.0)
PRESS = np.column_stack([np.linspace(-3.0, 3.0, N), np.full(N, 1.5)])  # a known displacement, px


@pytest.fixture(autouse=True)
def _domain(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain(21)))


def image_msg(positions, stamp, seed=0, **kwargs):
    from tactile_common.image_conversion import numpy_to_image

    pixels = render(positions, rng=np.random.default_rng(seed), **kwargs)
    return numpy_to_image(pixels, 'mono8', stamp, 'tactip_camera')


class Harness:
    """The tracker node plus a helper node that feeds it and records what it publishes."""

    def __init__(self, ros, **params):
        from diagnostic_msgs.msg import DiagnosticStatus
        from geometry_msgs.msg import PoseStamped
        from marker_tracker.tracker_node import TrackerNode
        from rclpy.parameter import Parameter
        from sensor_msgs.msg import Image
        from tactile_common.qos import EVENT_QOS, SENSOR_QOS, STATUS_QOS

        from tactile_common import topics
        from tactile_msgs.msg import MarkerFrame, TapEvent, TapObservation

        self.ros = ros
        overrides = [Parameter(k, value=v) for k, v in {'status_period_s': 0.2, **params}.items()]
        self.node = ros.add(TrackerNode(context=ros.context, parameter_overrides=overrides))
        self.peer = ros.node('tracker_test_peer')
        self.frames, self.taps, self.status = [], [], []
        self.image_pub = self.peer.create_publisher(Image, topics.IMAGE_RAW, SENSOR_QOS)
        self.event_pub = self.peer.create_publisher(TapEvent, topics.ROBOT_TAP_EVENT, EVENT_QOS)
        self.pose_pub = self.peer.create_publisher(PoseStamped, topics.ROBOT_POSE, EVENT_QOS)
        self.peer.create_subscription(
            MarkerFrame, topics.DISPLACEMENT, self.frames.append, SENSOR_QOS
        )
        self.peer.create_subscription(
            TapObservation, topics.TAP_OBSERVATION, self.taps.append, EVENT_QOS
        )
        self.peer.create_subscription(
            DiagnosticStatus, '/marker_tracker/status', self.status.append, STATUS_QOS
        )
        ros.wait_for(
            lambda: (
                self.image_pub.get_subscription_count()
                and self.event_pub.get_subscription_count()
                and self.pose_pub.get_subscription_count()
                and self.frames is not None
                and self.peer.count_publishers(topics.DISPLACEMENT)
            )
        )
        self.TapEvent = TapEvent
        self.PoseStamped = PoseStamped

    def now(self):
        return self.peer.get_clock().now().to_msg()

    def send_until_tracked(self, positions, seed=0, stamp=None, **kwargs):
        """Publish one frame (re-sent if best effort drops it) until its MarkerFrame comes back;
        ``stamp``: its capture time in seconds (default now)."""
        if stamp is not None:
            from builtin_interfaces.msg import Time

            stamp = Time(sec=int(stamp), nanosec=int(round((stamp % 1) * 1e9)))
        msg = image_msg(positions, stamp or self.now(), seed, **kwargs)
        stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)

        def echoed():
            if not any((f.header.stamp.sec, f.header.stamp.nanosec) == stamp for f in self.frames):
                self.image_pub.publish(msg)
                return False
            return True

        self.ros.wait_for(echoed, timeout=10.0, period=0.05)
        return next(
            f for f in self.frames if (f.header.stamp.sec, f.header.stamp.nanosec) == stamp
        )

    def build_reference(self):
        def tracking():
            self.image_pub.publish(image_msg(REFERENCE, self.now()))
            return bool(self.frames)

        self.ros.wait_for(tracking, timeout=10.0, period=0.05)

    def status_value(self, key):
        for status in reversed(self.status):
            for kv in status.values:
                if kv.key == key:
                    return kv.value
        return None

    def tap_event(self, tap_id, phase):
        self.event_pub.publish(self.TapEvent(header=self._header(), tap_id=tap_id, phase=phase))

    def _header(self):
        from std_msgs.msg import Header

        return Header(stamp=self.now(), frame_id='work')


def test_frames_and_a_tap_event_give_one_averaged_observation(ros):
    h = Harness(ros, tap_window_s=0.0)  # frames here come as fast as the test loop, not at 30 Hz
    h.build_reference()
    pose = h.PoseStamped(header=h._header())
    pose.pose.position.x, pose.pose.position.z, pose.pose.orientation.w = 0.05, 0.011, 1.0
    h.pose_pub.publish(pose)
    ros.wait_for(lambda: h.node._pose is not None)
    h.tap_event(42, h.TapEvent.STARTED)
    h.tap_event(42, h.TapEvent.AT_DEPTH)
    ros.wait_for(lambda: h.node._taps.pending_tap == 42)
    for seed in range(1, 6):
        frame = h.send_until_tracked(REFERENCE + PRESS, seed=seed)
        assert frame.n_tracked == N and len(frame.displacement) == 2 * N and all(frame.tracked)
    ros.wait_for(lambda: h.taps, timeout=10.0)
    (tap,) = h.taps
    assert (
        tap.tap_id == 42 and tap.n_markers == N and tap.n_tracked == N and tap.frames_averaged == 5
    )
    reference = np.array(h.frames[-1].positions).reshape(-1, 2) - np.array(
        h.frames[-1].displacement
    ).reshape(-1, 2)
    np.testing.assert_allclose(reference, REFERENCE, atol=0.3)
    np.testing.assert_allclose(np.array(tap.displacement).reshape(-1, 2), PRESS, atol=0.3)
    assert tap.sensor_pose.position.x == pytest.approx(
        0.05
    ) and tap.sensor_pose.position.z == pytest.approx(0.011)


def test_debug_image_is_published_while_someone_listens(ros):
    from sensor_msgs.msg import Image
    from tactile_common.qos import SENSOR_QOS

    h = Harness(ros, debug_every_n=1)
    images = []
    h.peer.create_subscription(Image, '/tactip/debug_image', images.append, SENSOR_QOS)
    h.build_reference()

    def got_one():
        h.image_pub.publish(image_msg(REFERENCE + PRESS, h.now()))
        return images

    ros.wait_for(got_one, timeout=10.0, period=0.05)
    assert images[0].encoding == 'bgr8' and (images[0].width, images[0].height) == (640, 480)


def test_tap_timeout_emits_nothing_and_is_reported(ros):
    h = Harness(ros, tap_timeout_s=0.3)
    h.build_reference()
    h.tap_event(7, h.TapEvent.AT_DEPTH)
    ros.wait_for(lambda: h.status_value('tap_failures.timeout') == '1', timeout=10.0)
    assert not h.taps and h.node._taps.pending_tap is None


def test_at_depth_before_the_reference_is_reported(ros):
    h = Harness(ros)
    h.tap_event(3, h.TapEvent.AT_DEPTH)
    ros.wait_for(lambda: h.status_value('tap_failures.no_reference') == '1', timeout=10.0)


def test_bad_frames_are_rejected_counted_and_the_node_keeps_running(ros):
    from sensor_msgs.msg import Image

    h = Harness(ros)
    h.build_reference()
    good = image_msg(REFERENCE, h.now())
    wrong_encoding = Image(
        header=good.header,
        height=480,
        width=640,
        encoding='32FC1',
        step=2560,
        data=bytes(480 * 2560),
    )
    corrupt = Image(
        header=good.header, height=480, width=640, encoding='mono8', step=640, data=bytes(1000)
    )
    empty = Image(header=good.header, height=0, width=0, encoding='mono8', step=0, data=b'')
    small = image_msg(REFERENCE / 2, h.now(), shape=(240, 320))
    expected = {
        'wrong_encoding': wrong_encoding,
        'corrupt': corrupt,
        'empty': empty,
        'wrong_size': small,
    }

    def all_counted():
        for reason, msg in expected.items():
            if h.status_value(f'rejected.{reason}') in (None, '0'):
                h.image_pub.publish(msg)
        return all(h.status_value(f'rejected.{reason}') not in (None, '0') for reason in expected)

    ros.wait_for(all_counted, timeout=15.0, period=0.1)
    assert h.send_until_tracked(REFERENCE, seed=9).n_tracked == N


def test_parameters_are_validated_and_changeable_at_run_time(ros):
    from marker_tracker.tracker_node import TrackerNode
    from rclpy.parameter import Parameter

    h = Harness(ros)
    h.build_reference()
    node = h.node
    bad = node.set_parameters([Parameter('block_size', value=30)])[0]
    assert not bad.successful and 'block_size' in bad.reason
    assert node.set_parameters([Parameter('threshold', value=10.0)])[0].successful
    assert (
        node._detector.config.threshold == 10.0 and node._tracker.reference_ready
    )  # no reset needed
    assert node.set_parameters([Parameter('n_markers', value=37)])[0].successful
    assert node._tracker.n_markers == 37 and not node._tracker.reference_ready
    assert not node.set_parameters([Parameter('status_period_s', value=2.0)])[
        0
    ].successful  # read-only
    with pytest.raises(ValueError, match='max_jump'):
        TrackerNode(context=ros.context, parameter_overrides=[Parameter('max_jump', value=-1.0)])


def test_reset_reference_service(ros):
    from std_srvs.srv import Trigger

    h = Harness(ros)
    h.build_reference()
    client = h.peer.create_client(Trigger, '/marker_tracker/reset_reference')
    assert client.wait_for_service(timeout_sec=10.0)
    future = client.call_async(Trigger.Request())
    ros.wait_for(future.done, timeout=10.0)
    assert future.result().success and 'reference cleared' in future.result().message
    assert not h.node._tracker.reference_ready
    h.frames.clear()
    shifted = REFERENCE + (4.0, -2.0)
    frame = None

    def tracking_again():
        nonlocal frame
        h.image_pub.publish(image_msg(shifted, h.now()))
        frame = h.frames[-1] if h.frames else None
        return frame is not None

    ros.wait_for(tracking_again, timeout=10.0, period=0.05)
    np.testing.assert_allclose(
        np.array(frame.displacement), 0.0, atol=0.3
    )  # new reference = new rest pose


@pytest.mark.parametrize('max_gap_s,relocated', [(0.5, True), (0.0, False)])
def test_a_frame_after_a_gap_is_matched_straight_to_the_reference(ros, max_gap_s, relocated):
    from marker_tracker.correspondence import rotation_matrix

    h = Harness(ros, reference_frames=1, max_gap_s=max_gap_s)
    h.send_until_tracked(REFERENCE, stamp=100.0)
    angle = np.deg2rad(8.0)
    jumped = (REFERENCE - [320, 240]) @ rotation_matrix(angle).T + [320 + 36.0, 240 + 10.0]
    frame = h.send_until_tracked(jumped, seed=1, stamp=102.0)  # 2 s later, slid 1.2 spacings
    positions = np.array(frame.positions).reshape(-1, 2)
    right = frame.n_tracked == N and np.allclose(positions, jumped, atol=0.5)
    assert right == relocated
    if relocated:
        h.ros.wait_for(lambda: h.status_value('frames_relocated') == '1', timeout=5.0)


def test_noise_frames_keep_it_waiting_and_the_status_says_why(ros):
    h = Harness(ros)
    rng = np.random.default_rng(0)
    from tactile_common.image_conversion import numpy_to_image

    def refused():
        noise = rng.integers(0, 256, (480, 640), dtype=np.uint8)
        h.image_pub.publish(numpy_to_image(noise, 'mono8', h.now(), 'tactip_camera'))
        return int(h.status_value('reference_rejections.not_a_lattice') or 0) >= 2

    h.ros.wait_for(refused, timeout=15.0, period=0.1)
    latest = h.status[-1]
    assert 'do not form the 127-marker lattice' in latest.message
    assert h.status_value('state') == 'waiting' and not h.frames


def test_detector_file_gives_the_detector_parameters(ros, tmp_path):
    from marker_tracker.detection import DetectorConfig, save_detector_config
    from marker_tracker.tracker_node import TrackerNode
    from rclpy.parameter import Parameter

    path = tmp_path / 'cfg.yaml'
    save_detector_config(
        DetectorConfig(threshold=12.0, mask_radius=1.2, crop=(0, 0, 640, 480)), path
    )
    h = Harness(ros, detector_file=str(path), block_size=29)
    assert h.node.get_parameter('threshold').value == 12.0
    assert h.node.get_parameter('block_size').value == 29  # an explicit override still wins
    assert list(h.node.get_parameter('crop').value) == [0, 0, 640, 480]
    config = h.node._detector.config
    assert config.threshold == 12.0 and config.mask_radius == 1.2 and config.block_size == 29
    h.build_reference()
    with pytest.raises(ValueError, match='cannot read detector configuration'):
        TrackerNode(
            context=ros.context,
            parameter_overrides=[Parameter('detector_file', value=str(tmp_path / 'no.yaml'))],
        )


def test_every_tracker_parameter_is_live_or_read_only(ros):
    """Each live parameter reaches the detector, tracker, tap aggregator or frame checks."""
    from param_truth import check_parameters

    node = Harness(ros).node
    det = lambda name: lambda: getattr(node._detector.config, name)  # noqa: E731
    trk = lambda name: lambda: getattr(node._tracker, name)  # noqa: E731
    live = {
        'blur_sigma': (1.5, det('blur_sigma')),
        'block_size': (25, det('block_size')),
        'threshold': (9.0, det('threshold')),
        'min_area': (6, det('min_area')),
        'max_area': (900, det('max_area')),
        'min_fill': (0.5, det('min_fill')),
        'max_aspect': (2.5, det('max_aspect')),
        'mask_radius': (0.9, det('mask_radius')),
        'invert': (True, det('invert')),
        'downscale': (1, det('downscale')),
        'crop': ([10, 10, 600, 440], lambda: list(node._detector.config.crop)),
        'mask_center': ([300.0, 220.0], lambda: list(node._detector.config.mask_center)),
        'n_markers': (37, trk('n_markers')),
        'reference_frames': (3, trk('reference_frames')),
        'max_jump': (0.4, trk('max_jump')),
        'start_angle_deg': (30.0, trk('start_angle_deg')),
        'tap_frames': (4, lambda: node._taps.n_frames),
        'tap_timeout_s': (1.5, lambda: node._taps.timeout_s),
        'tap_window_s': (0.2, lambda: node._taps.window_s),
        'min_tracked_fraction': (1.0, lambda: node._taps.min_tracked / node._tracker.n_markers),
        # read at every frame from the node's values
        'expected_width': (640, lambda: node._values['expected_width']),
        'expected_height': (480, lambda: node._values['expected_height']),
        'debug_every_n': (2, lambda: node._values['debug_every_n']),
        'debug_full_scale_px': (8.0, lambda: node._values['debug_full_scale_px']),
        'max_gap_s': (1.0, lambda: node._values['max_gap_s']),
    }
    check_parameters(node, live)


def test_lost_markers_are_published_filled_by_the_one_rule_and_counted(ros):
    from tactile_common.lost_markers import fill_lost

    h = Harness(ros, tap_window_s=0.0)
    h.build_reference()
    press = (REFERENCE - REFERENCE[0]) @ np.array([[0.02, 0.01], [-0.01, 0.015]]) + [1.0, -0.5]
    hidden = np.array([5, 30, 70, 120])  # interior pins and a rim pin, lost in every frame
    visible = np.setdiff1d(np.arange(N), hidden)
    h.tap_event(7, h.TapEvent.AT_DEPTH)
    ros.wait_for(lambda: h.node._taps.pending_tap == 7)
    for seed in range(1, 6):
        frame = h.send_until_tracked((REFERENCE + press)[visible], seed=seed)
        assert frame.n_tracked == N - len(hidden) and not np.array(frame.tracked)[hidden].any()
    ros.wait_for(lambda: h.taps, timeout=10.0)
    (tap,) = h.taps
    assert tap.n_tracked == N - len(hidden) and tap.n_filled == len(hidden)
    assert np.flatnonzero(tap.filled).tolist() == hidden.tolist()
    values = np.array(tap.displacement, dtype=np.float64).reshape(-1, 2)
    reference = np.array(frame.positions).reshape(-1, 2) - np.array(frame.displacement).reshape(
        -1, 2
    )
    # the filled values are the rule applied to the tap's measured values, and near the truth
    measured = np.where(np.array(tap.filled)[:, None], np.nan, values)
    np.testing.assert_allclose(values, fill_lost(measured, reference), atol=1e-4)
    np.testing.assert_allclose(values[hidden], press[hidden], atol=0.3)
    ros.wait_for(lambda: h.status_value('taps_with_filled_markers') == '1', timeout=5.0)
    assert h.status_value('markers_filled') == str(len(hidden))

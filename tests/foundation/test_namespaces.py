"""Two sensor pipelines side by side, one per namespace (as ``--ros-args -r __ns:=/left``):
each sim camera and tracker talks only inside its namespace, so pressing the left sensor and
tapping it shows on /left and nothing on /right."""

import numpy as np
import pytest
from isolation import domain
from rclpy.parameter import Parameter

NAMESPACES = ('/left', '/right')


@pytest.fixture(autouse=True)
def _domain(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain(35)))


def test_two_pipelines_in_their_own_namespaces_do_not_cross_talk(ros):
    from geometry_msgs.msg import PoseStamped
    from marker_tracker.tracker_node import TrackerNode
    from sim_tactip.camera_node import SimCameraNode
    from tactile_common.qos import EVENT_QOS, SENSOR_QOS

    from tactile_msgs.msg import MarkerFrame, TapEvent, TapObservation

    frames = {ns: [] for ns in NAMESPACES}
    taps = {ns: [] for ns in NAMESPACES}
    for ns in NAMESPACES:
        camera = [Parameter('rate_hz', value=20.0), Parameter('noise', value=False)]
        ros.add(SimCameraNode(context=ros.context, namespace=ns, parameter_overrides=camera))
        ros.add(TrackerNode(context=ros.context, namespace=ns))
    peer = ros.node('namespace_test_peer')
    for ns in NAMESPACES:
        peer.create_subscription(
            MarkerFrame, f'{ns}/tactip/displacement', frames[ns].append, SENSOR_QOS
        )
        peer.create_subscription(TapObservation, f'{ns}/tactip/tap', taps[ns].append, EVENT_QOS)
    press = peer.create_publisher(PoseStamped, '/left/sim/sensor_pose', EVENT_QOS)
    events = peer.create_publisher(TapEvent, '/left/robot/tap_event', EVENT_QOS)

    ros.wait_for(lambda: all(len(frames[ns]) >= 3 for ns in NAMESPACES), timeout=60)
    names = {name for name, _ in peer.get_topic_names_and_types()}
    for ns in NAMESPACES:
        assert {f'{ns}/tactip/image_raw', f'{ns}/tactip/tap', f'{ns}/robot/tap_event'} <= names
    assert '/tactip/image_raw' not in names and '/tactip/displacement' not in names

    def peak(ns):
        last = frames[ns][-1]
        return float(np.abs(np.asarray(last.displacement)).max())

    pose = PoseStamped()
    pose.header.frame_id = 'work'
    pose.pose.position.z = 0.010 - 0.004  # 4 mm into stimulus 5's crest
    pose.pose.orientation.w = 1.0
    ros.wait_for(lambda: press.get_subscription_count(), timeout=10)
    ros.wait_for(lambda: press.publish(pose) or peak('/left') > 3.0, timeout=30, period=0.1)
    assert peak('/right') < 0.5  # the right sensor still touches nothing

    ros.wait_for(lambda: events.get_subscription_count(), timeout=10)
    event = TapEvent(tap_id=7, phase=TapEvent.AT_DEPTH)
    event.header.stamp = peer.get_clock().now().to_msg()
    events.publish(event)
    ros.wait_for(lambda: taps['/left'], timeout=20)
    assert taps['/left'][0].tap_id == 7 and taps['/left'][0].frames_averaged == 5
    assert not taps['/right']

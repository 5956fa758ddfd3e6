"""bridge_node + sim_controller as processes: the Tap action end to end, busy, cancel, MoveTo,
reconnect.

With sim_tactip's sim_camera installed, it runs too and the test checks that
camera frames arrive during the dwell (between AT_DEPTH and DONE).
"""

import math
import os
import threading

import pytest
from abb_graph import Process, executable
from isolation import domain, free_port
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

DOMAIN_ID = domain(31)
DWELL = 0.6


@pytest.fixture(autouse=True)
def _domain(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(DOMAIN_ID))


class Graph:
    def __init__(self, tmp_path):
        self.tmp = tmp_path
        self.port = free_port()
        self.sim = None
        self.start_sim()
        self.bridge = Process(
            'abb_rapid_bridge',
            'bridge_node',
            {
                'port': self.port,
                'dwell': DWELL,
                'tap_speed': 0.02,
                'travel_speed': 0.05,
                'reconnect_backoff': '[0.2, 0.5]',
                'reply_timeout': 1.0,
                'connect_timeout': 1.0,
            },
            DOMAIN_ID,
            tmp_path,
            node_name='bridge',
        )
        self.camera = Process('sim_tactip', 'sim_camera', {}, DOMAIN_ID, tmp_path)

    def start_sim(self):
        self.sim = Process(
            'abb_rapid_bridge',
            'sim_controller',
            {'port': self.port},
            DOMAIN_ID,
            self.tmp,
            node_name='sim_controller',
        )

    def stop(self):
        for p in (self.camera, self.bridge, self.sim):
            if p is not None:
                p.stop()


@pytest.fixture(scope='module')
def graph(tmp_path_factory):
    os.environ['ROS_DOMAIN_ID'] = str(DOMAIN_ID)
    g = Graph(tmp_path_factory.mktemp('abb_nodes'))
    yield g
    g.stop()
    assert g.bridge.proc.returncode == 0, g.bridge.log()


class Probe:
    """Subscriptions and clients of one test, on the ros fixture's executor."""

    def __init__(self, ros):
        from diagnostic_msgs.msg import DiagnosticStatus
        from geometry_msgs.msg import PoseStamped
        from rclpy.action import ActionClient
        from sensor_msgs.msg import Image
        from tactile_common.qos import EVENT_QOS, SENSOR_QOS, STATUS_QOS

        from tactile_msgs.action import Tap
        from tactile_msgs.msg import MarkerFrame, TapEvent
        from tactile_msgs.srv import MoveTo

        self.ros = ros
        self.node = ros.node('abb_probe')
        self.lock = threading.Lock()
        self.events, self.sim_poses, self.robot_poses, self.images, self.status = (
            [],
            [],
            [],
            [],
            {},
        )
        self.markers, self.status_history = [], []
        self.node.create_subscription(
            TapEvent, '/robot/tap_event', self._on(self.events), EVENT_QOS
        )
        # Keep every sim pose: the test's one executor also decodes 30 Hz images, and the lowest
        # (at-depth) pose must not be overwritten in a keep-last queue while it waits.
        self.node.create_subscription(
            PoseStamped,
            '/sim/sensor_pose',
            self._on(self.sim_poses),
            QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE),
        )
        self.node.create_subscription(
            PoseStamped, '/robot/pose', self._on(self.robot_poses), EVENT_QOS
        )
        self.node.create_subscription(
            Image, '/tactip/image_raw', self._on(self.images), SENSOR_QOS
        )
        self.node.create_subscription(
            MarkerFrame, '/tactip/sim/markers', self._on(self.markers), SENSOR_QOS
        )
        self.node.create_subscription(
            DiagnosticStatus, '/bridge/status', self._on_status, STATUS_QOS
        )
        self.tap = ActionClient(self.node, Tap, '/robot/tap')
        self.move = self.node.create_client(MoveTo, '/robot/move_to')
        self.Tap, self.MoveTo, self.TapEvent = Tap, MoveTo, TapEvent
        ros.wait_for(
            lambda: self.tap.server_is_ready() and self.move.service_is_ready(), timeout=30
        )
        ros.wait_for(lambda: self.status.get('connected') == 'True', timeout=30)
        # Discovery is per participant: a late match with sim_controller once left a tap with no
        # sim poses at all. Its idle-rate pose proves the match before any test moves the arm.
        ros.wait_for(lambda: self.sim_poses, timeout=30)

    def _on(self, store):
        def callback(msg):
            with self.lock:
                store.append((self.node.get_clock().now().nanoseconds, msg))

        return callback

    def _on_status(self, msg):
        self.status = {kv.key: kv.value for kv in msg.values}
        self.status_history.append(self.status)

    def send_tap(self, x=0.0, theta=0.0, depth=0.004, approach=0.001, wait=True):
        future = self.tap.send_goal_async(
            self.Tap.Goal(x=x, y=0.0, theta=theta, depth=depth, approach_height=approach)
        )
        self.ros.wait_for(future.done, timeout=10)
        handle = future.result()
        if not wait or not handle.accepted:
            return handle
        return self.result(handle)

    def result(self, handle):
        future = handle.get_result_async()
        self.ros.wait_for(future.done, timeout=30)
        return future.result()

    def phases(self, tap_id):
        with self.lock:
            return [(t, e.phase) for t, e in self.events if e.tap_id == tap_id]

    def call_move(self, x, y, z, yaw=0.0, speed=0.0):
        from geometry_msgs.msg import Pose

        pose = Pose()
        pose.position.x, pose.position.y, pose.position.z = x, y, z
        pose.orientation.w, pose.orientation.z = math.cos(yaw / 2), math.sin(yaw / 2)
        future = self.move.call_async(self.MoveTo.Request(pose=pose, speed=speed))
        self.ros.wait_for(future.done, timeout=30)
        return future.result()

    def last_sim_z(self):
        with self.lock:
            return self.sim_poses[-1][1].pose.position.z


def abs_mean(values):
    return sum(abs(v) for v in values) / max(1, len(values))


def test_tap_end_to_end(graph, ros):
    probe = Probe(ros)
    ros.wait_for(lambda: probe.images and probe.markers, timeout=60)
    result = probe.send_tap(x=0.002, theta=0.5).result
    assert result.success, result.message
    assert result.tap_id >= 1
    ros.wait_for(lambda: len(probe.phases(result.tap_id)) == 3, timeout=5)
    phases = probe.phases(result.tap_id)
    E = probe.TapEvent
    assert [p for _, p in phases] == [E.STARTED, E.AT_DEPTH, E.DONE]
    with probe.lock:
        zs = [m.pose.position.z for _, m in probe.sim_poses]
        at_depth_t = phases[1][0]
        dwell_end_t = at_depth_t + int(DWELL * 1e9)
        frames_in_dwell = sum(1 for t, _ in probe.images if at_depth_t <= t <= dwell_end_t)
        started_t = phases[0][0]
        before = [abs_mean(m.displacement) for t, m in probe.markers if t < started_t]
        during = [
            abs_mean(m.displacement) for t, m in probe.markers if at_depth_t <= t <= dwell_end_t
        ]
    assert min(zs) == pytest.approx(
        0.010 - 0.004, abs=2e-5
    )  # pressed exactly 4 mm below the crest
    assert min(zs) >= 0.006 - 2e-5  # and never deeper
    # the status timer kept running while the tap held the connection (multi-threaded executor)
    assert any(st.get('busy_with') == f'tap {result.tap_id}' for st in probe.status_history)
    ros.wait_for(lambda: probe.robot_poses, timeout=5)
    robot_pose = probe.robot_poses[-1][1]
    assert robot_pose.header.frame_id == 'work'
    assert robot_pose.pose.position.z == pytest.approx(0.015, abs=1e-5)  # retracted to clearance
    assert robot_pose.pose.position.x == pytest.approx(0.002, abs=1e-5)
    # the camera follows the controller's pose: frames keep coming during the dwell and show the
    # press
    assert frames_in_dwell >= 5, f'{frames_in_dwell} camera frames during the {DWELL} s dwell'
    assert before and during
    assert max(during) > 3 * max(before), (before, during)


def test_second_goal_while_busy_is_rejected(graph, ros):
    probe = Probe(ros)
    first = probe.send_tap(x=-0.003, wait=False)
    assert first.accepted
    second = probe.send_tap(x=0.003, wait=False)
    assert not second.accepted
    assert probe.result(first).result.success
    ros.wait_for(lambda: 'busy with tap' in probe.status.get('last_refusal', ''), timeout=5)


def test_cancel_during_dwell_retracts(graph, ros):
    from action_msgs.msg import GoalStatus

    probe = Probe(ros)
    handle = probe.send_tap(x=0.0, wait=False)
    assert handle.accepted
    ros.wait_for(
        lambda: any(e.phase == probe.TapEvent.AT_DEPTH for _, e in list(probe.events)), timeout=20
    )
    cancel = handle.cancel_goal_async()
    ros.wait_for(cancel.done, timeout=5)
    response = probe.result(handle)
    assert response.status == GoalStatus.STATUS_CANCELED
    assert not response.result.success and 'retracted' in response.result.message
    ros.wait_for(lambda: abs(probe.last_sim_z() - 0.015) < 1e-5, timeout=5)


def test_move_to_outside_workspace_is_refused_with_reason(graph, ros):
    probe = Probe(ros)
    z_before = probe.last_sim_z()
    response = probe.call_move(0.0, 0.0, 0.2)
    assert not response.success
    assert 'z = 200.0 mm is outside the workspace' in response.message
    response = probe.call_move(0.0, 0.0, 0.02, speed=0.5)
    assert not response.success and 'exceeds the limit 50.0 mm/s' in response.message
    response = probe.call_move(0.0, 0.0, 0.02, yaw=2.5)
    assert not response.success and 'yaw' in response.message
    assert probe.last_sim_z() == pytest.approx(z_before, abs=1e-9)
    response = probe.call_move(0.01, 0.01, 0.02)
    assert response.success, response.message
    ros.wait_for(lambda: abs(probe.last_sim_z() - 0.02) < 1e-6, timeout=5)


def test_a_limit_set_with_ros2_param_is_the_one_the_next_tap_is_checked_against(graph, ros):
    """ros2 param set on the running bridge: get shows the new workspace and a tap beyond it is
    refused with that limit's reason; a read-only parameter refuses the set."""
    import subprocess

    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN_ID))

    def ros2(*args):
        return subprocess.run(
            ['ros2', *args], env=env, capture_output=True, text=True, timeout=60
        ).stdout.strip()

    probe = Probe(ros)
    narrow = '[-0.2, 0.2, -0.1, 0.1, 0.005, 0.1]'
    assert ros2('param', 'set', '/bridge', 'workspace', narrow) == 'Set parameter successful'
    try:
        assert ros2('param', 'get', '/bridge', 'workspace') == (
            'Double values are: [-0.2, 0.2, -0.1, 0.1, 0.005, 0.1]'
        )
        result = probe.send_tap(x=0.25).result
        assert not result.success and 'x = 250.0 mm is outside the workspace' in result.message
        assert ros2('param', 'set', '/bridge', 'port', '5001') == (
            'Setting parameter failed: Trying to set a read-only parameter: port.'
        )
    finally:
        wide = '[-0.33, 0.33, -0.10, 0.10, 0.005, 0.10]'
        assert ros2('param', 'set', '/bridge', 'workspace', wide) == 'Set parameter successful'


def test_tap_cli(graph, tmp_path):
    import subprocess

    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN_ID))
    cli = [str(executable('abb_rapid_bridge', 'tap'))]
    done = subprocess.run(
        cli + ['--stimulus', '5', '--position-mm', '2', '--orientation-deg', '30'],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert (
        'x=2.0 mm' in done.stdout
        and 'phase AT_DEPTH' in done.stdout
        and 'succeeded' in done.stdout
    )
    refused = subprocess.run(
        cli + ['--stimulus', '9', '--y-mm', '150'],  # beyond the bridge's workspace box
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert refused.returncode == 1 and 'y = 150.0 mm is outside the workspace' in refused.stdout
    bad = subprocess.run(
        cli + ['--stimulus', '10'], env=env, capture_output=True, text=True, timeout=60
    )
    assert bad.returncode == 2 and 'unknown stimulus 10: stimuli are 1..9' in bad.stderr
    # 35 mm from stimulus 4's crest is on stimulus 5's side: refused, not tapped on the neighbour
    off_block = subprocess.run(
        cli + ['--stimulus', '4', '--position-mm', '35'],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert off_block.returncode == 2, off_block.stdout + off_block.stderr
    assert "beyond stimulus 4's block" in off_block.stderr


def test_controller_restart_fails_taps_clearly_then_reconnects(graph, ros):
    probe = Probe(ros)
    graph.sim.stop()
    ros.wait_for(lambda: probe.status.get('connected') == 'False', timeout=10)
    ros.wait_for(lambda: probe.status.get('disconnected_s'), timeout=10)  # how long, so far
    assert probe.status['last_outage_s'] == ''
    response = probe.send_tap(x=0.0)
    assert not response.result.success
    assert 'current pose unknown' in response.result.message
    connects = int(probe.status['connects'])
    graph.start_sim()
    ros.wait_for(
        lambda: (
            probe.status.get('connected') == 'True' and int(probe.status['connects']) > connects
        ),
        timeout=20,
    )
    ros.wait_for(lambda: probe.status.get('last_outage_s'), timeout=10)
    assert probe.status['disconnected_s'] == '' and float(probe.status['last_outage_s']) > 0
    response = probe.call_move(0.0, 0.0, 0.025)
    assert response.success, response.message


@pytest.mark.parametrize(
    'exe, params, reason',
    [
        ('bridge_node', {'workspace': '[0.1, -0.1, -0.1, 0.1, 0.0, 0.1]'}, 'xmin<xmax'),
        ('bridge_node', {'tap_speed': 0.2}, 'exceeds the limit 50.0 mm/s'),
        ('sim_controller', {'fault.nack_codes': "'2,42'"}, "'42' is not a command code"),
    ],
)
def test_invalid_parameters_stop_the_node_with_a_reason(tmp_path, exe, params, reason):
    process = Process('abb_rapid_bridge', exe, dict(params, port=free_port()), DOMAIN_ID, tmp_path)
    process.proc.wait(timeout=30)
    assert process.stop() == 2
    assert reason in process.log()

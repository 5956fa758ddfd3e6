"""live_view on a live simulated graph, watched by a Foxglove WebSocket protocol client.

Integration: sim_controller, sim_camera, tracker, bridge and live_view run as processes; the
test's client subscribes to every channel and checks the advertised schemas and what arrives
(images as the camera sends them, one annotation per tracked marker, the tip at the bridge's
pose, node health). Taps, predictions and decisions are published by the test itself: the
predictor and decision node are not part of this graph, and the tracker's and bridge's tests
make real tap observations (on a loaded machine a real tap can miss its frames). Viewers that
connect twice, vanish mid-stream or send garbage leave the node running. A second live_view
writes the same channels to an MCAP file.
"""

import json
import math
import sys
import threading
import time
from pathlib import Path

import pytest
from isolation import domain, free_port
from tactile_common.conversions import stamp_to_ns
from tactile_tools.foxglove_client import FoxgloveClient

from tactile_tools import live_view_core as core

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'abb_rapid_bridge'))
from abb_graph import Process  # noqa: E402

DOMAIN_ID = domain(37)
ALL_TOPICS = list(core.CHANNELS)


@pytest.fixture(autouse=True)
def _domain(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(DOMAIN_ID))


class Graph:
    def __init__(self, tmp_path):
        self.tmp = tmp_path
        robot_port = free_port()
        self.view_port = free_port()
        self.processes = [
            Process(
                'abb_rapid_bridge',
                'sim_controller',
                {'port': robot_port},
                DOMAIN_ID,
                tmp_path,
                node_name='sim_controller',
            ),
            # 15 Hz: half the camera's usual load on a shared machine.
            Process(
                'sim_tactip',
                'sim_camera',
                {'rate_hz': 15.0},
                DOMAIN_ID,
                tmp_path,
                node_name='sim_camera',
            ),
            Process(
                'marker_tracker',
                'tracker_node',
                {},
                DOMAIN_ID,
                tmp_path,
                node_name='tracker',
            ),
            Process(
                'abb_rapid_bridge',
                'bridge_node',
                {'port': robot_port},
                DOMAIN_ID,
                tmp_path,
                node_name='bridge',
            ),
        ]
        self.view = Process(
            'tactile_tools',
            'live_view',
            {'port': self.view_port},
            DOMAIN_ID,
            tmp_path,
            node_name='live_view',
        )
        self.url = f'ws://127.0.0.1:{self.view_port}'

    def stop(self):
        codes = {'live_view': self.view.stop()}
        for process in reversed(self.processes):
            process.stop()
        return codes


@pytest.fixture(scope='module')
def graph(tmp_path_factory):
    g = Graph(tmp_path_factory.mktemp('live_view'))
    yield g
    codes = g.stop()
    assert codes['live_view'] == 0, g.view.log()


class Probe:
    """The test's own view of the graph, and the publisher of predictions and decisions."""

    def __init__(self, ros):
        from geometry_msgs.msg import PoseStamped
        from tactile_common.qos import EVENT_QOS, SENSOR_QOS

        from tactile_msgs.msg import Decision, MarkerFrame, TactilePrediction, TapObservation

        self.ros = ros
        self.node = ros.node('live_view_probe')
        self.lock = threading.Lock()
        self.n_tracked = {}  # marker frame stamp (ns) -> n_tracked
        self.poses = []
        self.node.create_subscription(
            MarkerFrame, '/tactip/displacement', self._on_frame, SENSOR_QOS
        )
        self.node.create_subscription(PoseStamped, '/robot/pose', self._on(self.poses), EVENT_QOS)
        self.taps = self.node.create_publisher(TapObservation, '/tactip/tap', EVENT_QOS)
        self.predictions = self.node.create_publisher(
            TactilePrediction, '/tactip/prediction', EVENT_QOS
        )
        self.decisions = self.node.create_publisher(Decision, '/tactip/decision', EVENT_QOS)
        self.TapObservation = TapObservation
        ros.wait_for(lambda: self.poses and self.n_tracked, timeout=60)

    def _on(self, store):
        def callback(msg):
            with self.lock:
                store.append(msg)

        return callback

    def _on_frame(self, msg):
        with self.lock:
            self.n_tracked[stamp_to_ns(msg.header.stamp)] = msg.n_tracked

    def tap(self, tap_id, x):
        """A tap observation as the tracker sends it: the sensor 4 mm deep at x, yaw 0."""
        self.ros.wait_for(lambda: self.taps.get_subscription_count() >= 1, timeout=30)
        observation = self.TapObservation(tap_id=tap_id, n_markers=127, frames_averaged=5)
        observation.displacement = [0.0] * 254
        observation.sensor_pose.position.x, observation.sensor_pose.position.z = x, 0.006
        observation.sensor_pose.orientation.w = 1.0
        self.taps.publish(observation)
        return tap_id

    def subscriber_count(self, topic):
        return self.node.count_subscribers(topic)

    def status_of(self, topic) -> dict:
        """A dict that holds the latest key/values of a node's status topic."""
        from diagnostic_msgs.msg import DiagnosticStatus
        from tactile_common.qos import STATUS_QOS

        latest = {}
        self.node.create_subscription(
            DiagnosticStatus,
            topic,
            lambda msg: latest.update({kv.key: kv.value for kv in msg.values}),
            STATUS_QOS,
        )
        return latest


@pytest.fixture
def probe(ros, graph):
    return Probe(ros)


def timestamp_ns(text: str) -> int:
    """A protobuf JSON timestamp ('1970-01-01T00:00:12.000000034Z') as integer nanoseconds."""
    from google.protobuf.timestamp_pb2 import Timestamp

    stamp = Timestamp()
    stamp.FromJsonString(text)
    return stamp.ToNanoseconds()


def test_viewer_sees_the_graph(graph, probe):
    # Nobody watches yet: the view asks the tracker for no debug image and no marker frames.
    assert probe.subscriber_count('/tactip/debug_image') == 0
    viewer = FoxgloveClient(graph.url)
    try:
        assert viewer.subprotocol == 'foxglove.sdk.v1'
        viewer.wait_for_channels(ALL_TOPICS)
        for topic, schema_name in core.CHANNELS.items():
            channel = viewer.channels[topic]
            assert channel['schemaName'] == schema_name, topic
            if schema_name.startswith('foxglove.'):
                assert channel['encoding'] == channel['schemaEncoding'] == 'protobuf', topic
            else:
                assert (channel['encoding'], channel['schemaEncoding']) == ('json', 'jsonschema')
                assert json.loads(channel['schema']) == core.JSON_SCHEMAS[schema_name]
        viewer.subscribe(ALL_TOPICS)

        def live(m):
            return all(
                len(m.get(t, [])) >= 3
                for t in ('/tactip/image_raw', '/tactip/debug_image', '/view/markers')
            ) and any('tip' in {e['id'] for e in s['entities']} for s in m.get('/view/scene', []))

        viewer.receive_until(live, timeout=60)
        assert probe.subscriber_count('/tactip/debug_image') == 1  # now someone watches

        raw = viewer.messages['/tactip/image_raw'][-1]
        assert (raw['width'], raw['height'], raw['encoding']) == (640, 480, 'mono8')
        debug = viewer.messages['/tactip/debug_image'][-1]
        assert (debug['width'], debug['height'], debug['encoding']) == (640, 480, 'bgr8')

        matched = 0
        for annotations in viewer.messages['/view/markers']:
            rest = annotations['points'][0]
            stamp = timestamp_ns(rest['timestamp'])
            with probe.lock:
                n_tracked = probe.n_tracked.get(stamp)
            if n_tracked is not None:
                assert len(rest['points']) == n_tracked
                assert len(annotations['points'][1]['points']) == 2 * n_tracked
                matched += 1
        assert matched >= 2

        with probe.lock:
            bridge_pose = probe.poses[-1].pose
        tip = next(
            e
            for s in reversed(viewer.messages['/view/scene'])
            for e in s['entities']
            if e['id'] == 'tip'
        )
        apex = tip['spheres'][1]['pose']
        for axis in 'xyz':
            assert apex['position'].get(axis, 0.0) == pytest.approx(
                getattr(bridge_pose.position, axis), abs=1e-9
            )
            assert apex['orientation'].get(axis, 0.0) == pytest.approx(
                getattr(bridge_pose.orientation, axis), abs=1e-9
            )
        plate = next(
            e for e in viewer.messages['/view/scene'][-1]['entities'] if e['id'] == 'plate'
        )
        assert len(plate['lines']) == 9

        viewer.receive_until(
            lambda m: any(
                {'/tracker/status', '/bridge/status', '/live_view/status'}
                <= {n['topic'] for n in h['nodes']}
                for h in m.get('/view/health', [])
            ),
            timeout=30,
        )

    finally:
        viewer.close()
    # The last viewer left: the view lets go of the tracker's debug image again.
    probe.ros.wait_for(lambda: probe.subscriber_count('/tactip/debug_image') == 0, timeout=10)


def test_viewer_sees_a_tap_its_prediction_and_decision(graph, probe):
    viewer = FoxgloveClient(graph.url)
    try:
        viewer.wait_for_channels(ALL_TOPICS)
        watched = [t for t in ALL_TOPICS if t.startswith(('/view/prediction', '/view/density'))]
        viewer.subscribe(watched + ['/view/decision', '/view/scene'])
        tap_id = probe.tap(41, 0.001)

        def taps_in_scene(m):
            scene = m.get('/view/scene', [])
            return scene and [e for e in scene[-1]['entities'] if e['id'] == 'taps'][0].get(
                'spheres'
            )

        viewer.receive_until(taps_in_scene, timeout=20)  # the view has the tap
        publish_prediction_and_decision(probe, tap_id)
        viewer.receive_until(
            lambda m: m.get('/view/decision') and m.get('/view/density/position'), timeout=20
        )
        series = viewer.messages['/view/prediction/position'][-1]
        assert series['tap_id'] == tap_id and series['unit'] == 'mm'
        assert series['mode'] == pytest.approx(1.0)
        assert viewer.messages['/view/prediction/orientation'][-1]['mode'] == pytest.approx(20.0)
        density = viewer.messages['/view/density/position'][-1]
        assert len(density['x']) == len(density['density']) == 200
        decision = viewer.messages['/view/decision'][-1]
        assert decision['tap_ids'] == [tap_id] and decision['accepted']
        assert decision['reason'] == 'entropy 0.30 < 1.20 nats on position'

        def tap_in_scene(m):
            scenes = m.get('/view/scene', [])
            return scenes and any(e['id'] == 'estimated_crest' for e in scenes[-1]['entities'])

        viewer.receive_until(tap_in_scene, timeout=10)
        entities = {e['id']: e for e in viewer.messages['/view/scene'][-1]['entities']}
        (tap_sphere,) = entities['taps']['spheres']
        assert tap_sphere['pose']['position']['x'] == pytest.approx(0.001, abs=1e-4)
        crest = entities['estimated_crest']['lines'][0]['points']
        (x0, y0), (x1, y1) = ((p.get('x', 0.0), p.get('y', 0.0)) for p in crest)
        assert (x0 + x1) / 2 == pytest.approx(0.0, abs=2e-4)  # stimulus 5's crest, x = 0
        assert math.degrees(math.atan2(x1 - x0, y1 - y0)) == pytest.approx(20.0, abs=0.1)
    finally:
        viewer.close()


def publish_prediction_and_decision(probe, tap_id):
    from tactile_msgs.msg import Decision, GaussianMixture, QuantityEstimate, TactilePrediction

    def estimate(name, unit, value, sigma, entropy):
        return QuantityEstimate(
            name=name,
            unit=unit,
            mode=value,
            mean=value,
            std=sigma,
            entropy=entropy,
            mixture=GaussianMixture(weights=[1.0], means=[value], sigmas=[sigma]),
        )

    estimates = [
        estimate('position', 'm', 0.001, 0.0004, 0.3),
        estimate('orientation', 'rad', math.radians(20.0), 0.02, -1.0),
    ]
    for publisher in (probe.predictions, probe.decisions):  # best effort: matched first
        probe.ros.wait_for(lambda p=publisher: p.get_subscription_count() >= 1, timeout=30)
    # The tip was at yaw 0, 1 mm beside the crest, and perceives the ridge at 20 deg: the
    # estimated crest runs through x = 0 at 20 deg from the y axis.
    probe.predictions.publish(
        TactilePrediction(tap_id=tap_id, model_id='test', estimates=estimates)
    )
    probe.decisions.publish(
        Decision(
            tap_ids=[tap_id],
            estimates=estimates,
            accepted=True,
            reason='entropy 0.30 < 1.20 nats on position',
        )
    )


def test_viewers_that_misbehave_never_take_the_node_down(graph, probe):
    first, second = FoxgloveClient(graph.url), FoxgloveClient(graph.url)
    try:
        for viewer in (first, second):
            viewer.wait_for_channels(ALL_TOPICS)
            viewer.subscribe(['/tactip/image_raw', '/view/markers'])
        for viewer in (first, second):  # two at once: both are served
            viewer.receive_until(lambda m: len(m.get('/tactip/image_raw', [])) >= 2, timeout=30)
        # Garbage: binary junk, text that is not JSON, unknown ops, bad ids, a huge frame.
        first.ws.send(b'\x07garbage\x00\xff' * 100)
        first.ws.send('not json at all {')
        first.ws.send('{"op": "launchMissiles"}')
        first.ws.send('{"op": "subscribe", "subscriptions": [{"id": 99, "channelId": 123456}]}')
        first.ws.send('{"op": "unsubscribe", "subscriptionIds": [4242]}')
        first.ws.send('{"op": "subscribe"}')
        first.ws.send('x' * 2_000_000)
        # A viewer that vanishes mid-stream without a closing handshake.
        second.ws.socket.close()
    finally:
        first.close()
        second.close()
    # Subscribed, then gone without reading: its backlog is dropped, not queued in the node.
    stalled = FoxgloveClient(graph.url)
    stalled.wait_for_channels(ALL_TOPICS)
    stalled.subscribe(ALL_TOPICS)
    try:
        fresh = FoxgloveClient(graph.url)
        fresh.wait_for_channels(ALL_TOPICS)
        fresh.subscribe(['/tactip/image_raw'])
        fresh.receive_until(lambda m: len(m.get('/tactip/image_raw', [])) >= 5, timeout=30)
        fresh.close()
    finally:
        stalled.ws.socket.close()
    assert graph.view.alive(), graph.view.log()


def test_mcap_mode_writes_the_same_channels(graph, probe, tmp_path):
    from mcap.reader import make_reader

    path = tmp_path / 'view.mcap'
    recorder = Process(
        'tactile_tools',
        'live_view',
        {'port': 0, 'mcap_path': str(path)},
        DOMAIN_ID,
        tmp_path,
        node_name='live_view_file',
    )
    status = probe.status_of('/live_view_file/status')
    try:
        # The file watches every channel: the view takes images, and hears the test's topics.
        probe.ros.wait_for(lambda: int(status.get('accepted./tactip/image_raw', 0)), timeout=60)
        for topic in ('/tactip/tap', '/tactip/prediction', '/tactip/decision'):
            probe.ros.wait_for(lambda t=topic: probe.subscriber_count(t) >= 2, timeout=30)
        tap_id = probe.tap(42, -0.002)
        publish_prediction_and_decision(probe, tap_id)
        probe.ros.wait_for(lambda: int(status.get('accepted.decisions', 0)), timeout=30)
        time.sleep(1.5)  # a scene and a health update after the decision
    finally:
        assert recorder.stop() == 0, recorder.log()
    assert path.exists() and not path.with_suffix('.mcap.partial').exists()
    counts = {}
    with open(path, 'rb') as handle:
        reader = make_reader(handle)
        summary = reader.get_summary()
        schemas = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        for _schema, channel, _message in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    # A channel enters the file with its first message: every one but curvature, of which
    # the test's predictions have none.
    shown = {t: name for t, name in core.CHANNELS.items() if not t.endswith('/curvature')}
    assert schemas == shown
    assert all(counts[topic] >= 1 for topic in shown)

"""view_recording: a tactip_driver recording becomes the live view's channels in a Foxglove MCAP.

The recording is written here with tactip_driver's own recorder (ROS 2 CDR, ros2msg schemas):
images, marker frames, a tap, its prediction and decision, robot poses, a status and a topic
the view does not show, plus a marker frame it cannot show.
"""

import json

import pytest
from mcap.reader import make_reader
from rclpy.serialization import serialize_message
from tactile_tools.foxglove_client import protobuf_class
from tactip_driver.mcap_io import McapRecorder

from tactile_msgs.msg import (
    Decision,
    GaussianMixture,
    MarkerFrame,
    QuantityEstimate,
    TactilePrediction,
    TapObservation,
)
from tactile_tools import view_recording

SECOND = 1_000_000_000


def write_recording(path):
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import Image
    from std_msgs.msg import String

    recorder = McapRecorder(str(path))
    topics = {
        '/tactip/image_raw': 'sensor_msgs/msg/Image',
        '/tactip/displacement': 'tactile_msgs/msg/MarkerFrame',
        '/tactip/tap': 'tactile_msgs/msg/TapObservation',
        '/tactip/prediction': 'tactile_msgs/msg/TactilePrediction',
        '/tactip/decision': 'tactile_msgs/msg/Decision',
        '/robot/pose': 'geometry_msgs/msg/PoseStamped',
        '/tracker/status': 'diagnostic_msgs/msg/DiagnosticStatus',
        '/chatter': 'std_msgs/msg/String',
    }
    for topic, type_name in topics.items():
        recorder.add_topic(topic, type_name)

    def write(topic, msg, t):
        recorder.write(topic, serialize_message(msg), int(t * SECOND))

    for i in range(20):  # 2 s of 10 Hz images, marker frames and poses
        t = 100.0 + 0.1 * i
        image = Image(width=8, height=4, encoding='mono8', step=8, data=bytes(32))
        image.header.stamp.sec, image.header.stamp.nanosec = int(t), int(t % 1 * 1e9)
        write('/tactip/image_raw', image, t)
        frame = MarkerFrame(
            n_markers=3,
            n_tracked=2,
            positions=[10.0, 10.0, 20.0, 10.0, 30.0, 10.0],
            displacement=[1.0, 0.0, 0.0, 1.0, 0.0, 0.0],
            tracked=[True, True, False],
        )
        write('/tactip/displacement', frame, t)
        pose = PoseStamped()
        pose.pose.position.x, pose.pose.position.z, pose.pose.orientation.w = 0.071, 0.006, 1.0
        write('/robot/pose', pose, t)
    bad = MarkerFrame(n_markers=3, positions=[1.0], displacement=[1.0], tracked=[True])
    write('/tactip/displacement', bad, 102.0)
    tap = TapObservation(tap_id=5)
    tap.sensor_pose.position.x, tap.sensor_pose.position.z = 0.071, 0.006
    tap.sensor_pose.orientation.w = 1.0
    write('/tactip/tap', tap, 101.0)
    estimates = [
        QuantityEstimate(
            name='position',
            unit='m',
            mode=0.001,
            mean=0.001,
            std=0.0005,
            entropy=0.2,
            mixture=GaussianMixture(weights=[1.0], means=[0.001], sigmas=[0.0005]),
        ),
        QuantityEstimate(
            name='orientation',
            unit='rad',
            mode=0.0,
            mean=0.0,
            std=0.01,
            entropy=-2.0,
            mixture=GaussianMixture(weights=[1.0], means=[0.0], sigmas=[0.01]),
        ),
    ]
    write('/tactip/prediction', TactilePrediction(tap_id=5, estimates=estimates), 101.2)
    write(
        '/tactip/decision',
        Decision(tap_ids=[5], estimates=estimates, accepted=True, reason='sure'),
        101.3,
    )
    status = DiagnosticStatus(
        name='tracker', message='tracking', values=[KeyValue(key='fps', value='30')]
    )
    write('/tracker/status', status, 101.5)
    write('/chatter', String(data='hello'), 101.6)
    recorder.close()


def read_view(path):
    messages = {}
    with open(path, 'rb') as handle:
        for schema, channel, message in make_reader(handle).iter_messages():
            if channel.message_encoding == 'json':
                decoded = json.loads(message.data)
            else:
                cls = protobuf_class(schema.name, schema.data)
                decoded = cls.FromString(message.data)
            messages.setdefault(channel.topic, []).append((message.log_time, decoded))
    return messages


def test_recording_converts_to_the_live_view_channels(tmp_path, capsys):
    source, output = tmp_path / 'run.mcap', tmp_path / 'run.view.mcap'
    write_recording(source)
    assert view_recording.main([str(source), '-o', str(output)]) == 0
    report = capsys.readouterr().out
    assert 'skipped./chatter: 1' in report and 'rejected.marker_length: 1' in report
    assert not (tmp_path / 'run.view.mcap.partial').exists()
    view = read_view(output)
    assert len(view['/tactip/image_raw']) == 20 and len(view['/view/markers']) == 20
    assert view['/tactip/image_raw'][0][0] == 100 * SECOND  # the recorded log times
    assert [len(p.points) for p in view['/view/markers'][0][1].points] == [2, 4, 2]
    ((_, series),) = view['/view/prediction/position']
    assert series['mode'] == pytest.approx(1.0) and series['unit'] == 'mm'
    ((_, decision),) = view['/view/decision']
    assert decision['accepted'] and decision['reason'] == 'sure'
    # Scenes every 0.2 s of recorded time, and the last state at the end: the tap, its crest.
    scenes = view['/view/scene']
    assert 10 <= len(scenes) <= 12
    entities = {e.id: e for e in scenes[-1][1].entities}
    assert len(entities['taps'].spheres) == 1
    assert entities['tip'].spheres[1].pose.position.x == pytest.approx(0.071)
    crest = entities['estimated_crest'].lines[0].points
    assert crest[0].x == pytest.approx(0.070) and crest[1].x == pytest.approx(0.070)
    health = view['/view/health'][-1][1]['nodes']
    assert [(n['topic'], n['values']) for n in health] == [('/tracker/status', {'fps': '30'})]


def test_a_namespaced_recording_is_read_in_its_namespace(tmp_path, capsys):
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Image

    source, output = tmp_path / 'left.mcap', tmp_path / 'left.view.mcap'
    recorder = McapRecorder(str(source))
    for topic in ('/left/tactip/image_raw', '/tactip/image_raw'):
        recorder.add_topic(topic, 'sensor_msgs/msg/Image')
        image = Image(width=2, height=2, encoding='mono8', step=2, data=bytes(4))
        recorder.write(topic, serialize_message(image), 5 * SECOND)
    recorder.close()
    args = [str(source), '-o', str(output), '--namespace', '/left']
    assert view_recording.main(args) == 0
    assert 'skipped./tactip/image_raw: 1' in capsys.readouterr().out  # another pipeline's
    assert len(read_view(output)['/tactip/image_raw']) == 1


def test_a_missing_recording_is_a_clear_error(tmp_path, capsys):
    assert view_recording.main([str(tmp_path / 'none.mcap'), '-o', str(tmp_path / 'o')]) == 1
    assert 'no recording at' in capsys.readouterr().err
    assert not (tmp_path / 'o').exists() and not (tmp_path / 'o.partial').exists()


def test_an_existing_output_is_not_overwritten(tmp_path, capsys):
    source, output = tmp_path / 'run.mcap', tmp_path / 'view.mcap'
    write_recording(source)
    output.write_bytes(b'keep me')
    assert view_recording.main([str(source), '-o', str(output)]) == 1
    assert 'exists' in capsys.readouterr().err and output.read_bytes() == b'keep me'

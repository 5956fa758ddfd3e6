"""MCAP writing and reading: schemas from the installed .msg files, footer on close, interrupted
files."""

import os

import numpy as np
import pytest
from geometry_msgs.msg import Pose
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import serialize_message
from tactile_common.image_conversion import numpy_to_image
from tactip_driver.mcap_io import (
    McapIoError,
    McapRecorder,
    McapRecording,
    decode,
    message_definition,
)

from tactile_msgs.msg import TapObservation


def test_definition_holds_every_nested_type_once_in_ros2msg_form():
    text = message_definition('tactile_msgs/msg/TapObservation')
    sections = text.split('=' * 80 + '\n')
    names = [section.splitlines()[0] for section in sections[1:]]
    assert names == [
        'MSG: std_msgs/Header',
        'MSG: geometry_msgs/Pose',
        'MSG: builtin_interfaces/Time',
        'MSG: geometry_msgs/Point',
        'MSG: geometry_msgs/Quaternion',
    ]
    assert sections[0].startswith('# One tap') and 'float32[] displacement' in sections[0]


def test_unknown_types_are_a_clear_error():
    with pytest.raises(McapIoError, match='not in the ament index'):
        message_definition('no_such_msgs/msg/Thing')
    with pytest.raises(McapIoError, match='does not exist'):
        message_definition('std_msgs/msg/NoSuchThing')
    with pytest.raises(McapIoError, match='not a message type name'):
        message_definition('Image')


def observation(tap_id):
    return TapObservation(
        tap_id=tap_id,
        n_markers=2,
        n_tracked=2,
        frames_averaged=5,
        displacement=[0.5, -1.0, 2.0, 0.25],
        sensor_pose=Pose(),
    )


def test_recording_is_partial_until_closed_then_readable_by_mcap_ros2(tmp_path):
    path = tmp_path / 'run.mcap'
    recorder = McapRecorder(str(path))
    recorder.add_topic('/tactip/tap', 'tactile_msgs/msg/TapObservation')
    recorder.add_topic('/tactip/image_raw', 'sensor_msgs/msg/Image')
    image = numpy_to_image(np.arange(12, dtype=np.uint8).reshape(3, 4), 'mono8', frame_id='cam')
    for i in range(3):
        recorder.write('/tactip/tap', serialize_message(observation(i)), 1_000 + i)
    recorder.write('/tactip/image_raw', serialize_message(image), 2_000)
    assert os.path.exists(str(path) + '.partial') and not path.exists()
    recorder.close()
    assert path.exists() and not os.path.exists(str(path) + '.partial')
    # An independent reader (mcap + mcap_ros2's decoder) sees a ROS 2 profile file with ros2msg
    # schemas.
    with open(path, 'rb') as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        decoded = [
            (channel.topic, schema.encoding, message)
            for schema, channel, _, message in reader.iter_decoded_messages()
        ]
    assert [entry[0] for entry in decoded] == ['/tactip/tap'] * 3 + ['/tactip/image_raw']
    assert all(entry[1] == 'ros2msg' for entry in decoded)
    assert [entry[2].tap_id for entry in decoded[:3]] == [0, 1, 2]
    assert list(decoded[0][2].displacement) == [0.5, -1.0, 2.0, 0.25]
    assert bytes(decoded[3][2].data) == bytes(range(12)) and decoded[3][2].header.frame_id == 'cam'
    recording = McapRecording(str(path))
    assert recording.complete
    assert recording.topics == {
        '/tactip/tap': 'tactile_msgs/msg/TapObservation',
        '/tactip/image_raw': 'sensor_msgs/msg/Image',
    }


def test_an_interrupted_recording_reads_up_to_its_last_flushed_chunk(tmp_path):
    path = tmp_path / 'cut.mcap'
    recorder = McapRecorder(str(path), chunk_size=1 << 30)
    recorder.add_topic('/tactip/tap', 'tactile_msgs/msg/TapObservation')
    for i in range(10):
        recorder.write('/tactip/tap', serialize_message(observation(i)), 1_000 + i)
    recorder.flush()
    for i in range(10, 15):
        recorder.write('/tactip/tap', serialize_message(observation(i)), 1_000 + i)
    # The process dies here: no close(), no footer; the last five are still in memory.
    partial = str(path) + '.partial'
    recording = McapRecording(partial)
    assert not recording.complete
    assert [decode(message).tap_id for message in recording.messages()] == list(range(10))
    # And a file cut in the middle of a chunk keeps the chunks before it.
    data = open(partial, 'rb').read()
    recorder.flush()
    whole = open(partial, 'rb').read()
    cut = tmp_path / 'cut_mid_chunk.mcap'
    cut.write_bytes(whole[: len(data) + (len(whole) - len(data)) // 2])
    assert [decode(message).tap_id for message in McapRecording(str(cut)).messages()] == list(
        range(10)
    )


def test_existing_output_is_not_overwritten_unless_asked(tmp_path):
    path = tmp_path / 'run.mcap'
    path.write_bytes(b'precious')
    with pytest.raises(McapIoError, match='already exists'):
        McapRecorder(str(path))
    McapRecorder(str(path), overwrite=True).close()
    assert McapRecording(str(path)).complete
    with pytest.raises(McapIoError, match='does not exist'):
        McapRecorder(str(tmp_path / 'missing' / 'run.mcap'))
    with pytest.raises(McapIoError, match='unknown compression'):
        McapRecorder(str(tmp_path / 'x.mcap'), compression='gzip')


def test_a_file_that_is_not_mcap_reads_as_empty_and_incomplete(tmp_path):
    path = tmp_path / 'junk.mcap'
    path.write_bytes(b'\x00' * 100)
    recording = McapRecording(str(path))
    assert not recording.complete and recording.topics == {}
    with pytest.raises(McapIoError, match='no recording'):
        McapRecording(str(tmp_path / 'none.mcap'))

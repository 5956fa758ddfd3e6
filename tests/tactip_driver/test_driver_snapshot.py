"""snapshot: frames of the live image topic saved as files, in another process."""

import os
import subprocess

import cv2
import numpy as np
import pytest
from isolation import domain
from sensor_msgs.msg import Image
from tactile_common.image_conversion import ImageConversionError, numpy_to_image
from tactile_common.qos import SENSOR_QOS
from tactip_driver.snapshot import encode_frame, snapshot_paths

DOMAIN = str(domain(50))


@pytest.fixture(autouse=True)
def _domain(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', DOMAIN)


def test_paths_for_one_and_several_frames(tmp_path):
    assert snapshot_paths(str(tmp_path / 'init.png'), 1) == [tmp_path / 'init.png']
    assert [p.name for p in snapshot_paths(str(tmp_path / 'ref.png'), 3)] == [
        'ref_0.png',
        'ref_1.png',
        'ref_2.png',
    ]


@pytest.mark.parametrize('encoding', ['mono8', 'rgb8', 'bgr8', 'mono16'])
def test_frames_round_trip_through_the_file(tmp_path, encoding):
    rng = np.random.default_rng(0)
    shape = (24, 32, 3) if encoding in ('rgb8', 'bgr8') else (24, 32)
    dtype = np.uint16 if encoding == 'mono16' else np.uint8
    pixels = rng.integers(0, np.iinfo(dtype).max, size=shape, dtype=dtype)
    path = tmp_path / 'frame.png'
    path.write_bytes(encode_frame(numpy_to_image(pixels, encoding), '.png'))
    back = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    expected = pixels[..., ::-1] if encoding == 'rgb8' else pixels  # files hold BGR
    np.testing.assert_array_equal(back, expected)


def test_frame_of_an_unknown_encoding_is_refused():
    frame = Image(height=4, width=4, encoding='32FC1', step=16, data=bytes(64))
    with pytest.raises(ImageConversionError, match='unsupported encoding'):
        encode_frame(frame, '.png')


def test_saves_live_frames_and_says_when_there_are_none(ros, tmp_path):
    env = dict(os.environ, ROS_DOMAIN_ID=DOMAIN)
    command = ['ros2', 'run', 'tactip_driver', 'snapshot', '--out', str(tmp_path / 'ref.png')]
    quiet = subprocess.run(
        [*command, '--timeout', '1', '--topic', '/nobody'],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert quiet.returncode == 1 and '0 of 1 frames from /nobody' in quiet.stderr
    wrong = subprocess.run(
        [*command[:-1], str(tmp_path / 'ref.txt')], env=env, capture_output=True
    )
    assert wrong.returncode == 2 and b'--out must end in one of' in wrong.stderr
    node = ros.node('camera_stand_in')
    publisher = node.create_publisher(Image, '/tactip/image_raw', SENSOR_QOS)
    pixels = np.arange(48 * 64, dtype=np.uint16).reshape(48, 64).astype(np.uint8)
    node.create_timer(0.05, lambda: publisher.publish(numpy_to_image(pixels, 'mono8')))
    saved = subprocess.run(
        [*command, '--count', '2', '--every', '0.2', '--timeout', '20'],
        env=env,
        capture_output=True,
        text=True,
        timeout=90,
    )
    assert saved.returncode == 0, saved.stderr
    for name in ('ref_0.png', 'ref_1.png'):
        np.testing.assert_array_equal(
            cv2.imread(str(tmp_path / name), cv2.IMREAD_UNCHANGED), pixels
        )

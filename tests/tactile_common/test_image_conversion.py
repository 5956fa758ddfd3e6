"""tactile_common.image_conversion against hand-built sensor_msgs/Image messages.

Every message here is assembled byte by byte (rows padded, byte order chosen)
rather than produced by numpy_to_image, so the decoder is checked against the
wire format and not against its own inverse.
"""

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Image
from tactile_common.image_conversion import (
    ImageConversionError,
    image_to_numpy,
    numpy_to_image,
    to_mono8,
)

PAD = b'\xee'  # padding bytes get a value no pixel below has, so leaking padding shows up


def hand_built(encoding, rows, step, big_endian=False):
    """An Image whose rows (lists of bytes objects, already packed) are padded to ``step``."""
    msg = Image()
    msg.height = len(rows)
    msg.encoding = encoding
    msg.is_bigendian = int(big_endian)
    msg.step = step
    msg.data = b''.join(row + PAD * (step - len(row)) for row in rows)
    return msg


def test_mono8_with_padded_rows():
    msg = hand_built('mono8', [bytes([1, 2, 3]), bytes([4, 5, 6])], step=8)
    msg.width = 3
    pixels = image_to_numpy(msg)
    assert pixels.dtype == np.uint8 and pixels.shape == (2, 3)
    np.testing.assert_array_equal(pixels, [[1, 2, 3], [4, 5, 6]])


@pytest.mark.parametrize('big_endian', [False, True])
def test_mono16_either_byte_order_with_padded_rows(big_endian):
    values = [[1, 256, 65535], [513, 0, 4660]]
    fmt = '>3H' if big_endian else '<3H'
    msg = hand_built(
        'mono16', [struct.pack(fmt, *row) for row in values], step=10, big_endian=big_endian
    )
    msg.width = 3
    pixels = image_to_numpy(msg)
    assert pixels.dtype == np.uint16 and pixels.dtype.isnative
    np.testing.assert_array_equal(pixels, values)


def test_bgr8_and_rgb8_keep_channel_order_with_padded_rows():
    row0 = bytes([10, 20, 30, 11, 21, 31])  # two pixels, three channels each
    row1 = bytes([12, 22, 32, 13, 23, 33])
    for encoding in ('bgr8', 'rgb8'):
        msg = hand_built(encoding, [row0, row1], step=9)
        msg.width = 2
        pixels = image_to_numpy(msg)
        assert pixels.shape == (2, 2, 3)
        np.testing.assert_array_equal(pixels[0, 1], [11, 21, 31])
        np.testing.assert_array_equal(pixels[1, 0], [12, 22, 32])


def test_result_is_an_independent_copy():
    msg = hand_built('mono8', [bytes([7, 8])], step=2)
    msg.width = 2
    pixels = image_to_numpy(msg)
    pixels[0, 0] = 99
    assert bytes(msg.data)[0] == 7


def test_a_message_that_went_through_serialization_decodes():
    """After the wire, Image.data is an array.array, not bytes."""
    msg = hand_built('mono16', [struct.pack('>2H', 300, 7)], step=6, big_endian=True)
    msg.width = 2
    received = deserialize_message(serialize_message(msg), Image)
    np.testing.assert_array_equal(image_to_numpy(received), [[300, 7]])


@pytest.mark.parametrize(
    'encoding,shape,dtype',
    [
        ('mono8', (3, 4), np.uint8),
        ('mono16', (2, 5), np.uint16),
        ('bgr8', (3, 2, 3), np.uint8),
        ('rgb8', (1, 1, 3), np.uint8),
    ],
)
def test_numpy_to_image_packs_rows_and_round_trips(encoding, shape, dtype):
    array = np.arange(np.prod(shape), dtype=dtype).reshape(shape) * 37
    msg = numpy_to_image(array, encoding, frame_id='tactip_camera')
    itemsize = np.dtype(dtype).itemsize
    channels = shape[2] if len(shape) == 3 else 1
    assert msg.step == shape[1] * channels * itemsize
    assert len(msg.data) == msg.step * shape[0]
    assert msg.header.frame_id == 'tactip_camera'
    np.testing.assert_array_equal(image_to_numpy(msg), array)


@settings(max_examples=60, deadline=None)
@given(
    encoding=st.sampled_from(['mono8', 'mono16', 'bgr8', 'rgb8']),
    height=st.integers(1, 6),
    width=st.integers(1, 6),
    padding=st.integers(0, 7),
    big_endian=st.booleans(),
    seed=st.integers(0, 2**31),
)
def test_any_padding_and_byte_order_decodes_to_the_packed_pixels(
    encoding, height, width, padding, big_endian, seed
):
    dtype = np.uint16 if encoding == 'mono16' else np.uint8
    channels = 3 if encoding in ('bgr8', 'rgb8') else 1
    shape = (height, width, channels) if channels > 1 else (height, width)
    pixels = (
        np.random.default_rng(seed)
        .integers(0, np.iinfo(dtype).max, size=shape, endpoint=True)
        .astype(dtype)
    )
    wire = pixels.astype(np.dtype(dtype).newbyteorder('>' if big_endian else '<'))
    rows = [wire[r].tobytes() for r in range(height)]
    msg = hand_built(encoding, rows, step=len(rows[0]) + padding, big_endian=big_endian)
    msg.width = width
    np.testing.assert_array_equal(image_to_numpy(msg), pixels)


def bad(**fields):
    msg = Image(height=2, width=2, encoding='mono8', step=2, data=bytes(4))
    for name, value in fields.items():
        setattr(msg, name, value)
    return msg


@pytest.mark.parametrize(
    'msg,needle',
    [
        (bad(encoding='yuv422'), 'unsupported encoding'),
        (bad(encoding=''), 'unsupported encoding'),
        (bad(step=1), 'smaller than one row'),
        (bad(data=bytes(3)), 'expected step'),
        (bad(height=0, data=b''), 'empty image'),
        (bad(width=0, step=0), 'empty image'),
        (bad(encoding='mono16', step=3, data=bytes(6)), 'smaller than one row'),
    ],
)
def test_bad_messages_raise_a_clear_error(msg, needle):
    with pytest.raises(ImageConversionError, match=needle):
        image_to_numpy(msg)


@pytest.mark.parametrize(
    'array,encoding,needle',
    [
        (np.zeros((2, 2), np.uint8), 'jpeg', 'unsupported encoding'),
        (np.zeros((2, 2, 3), np.uint8), 'mono8', 'needs shape'),
        (np.zeros((2, 2), np.uint8), 'bgr8', 'needs shape'),
        (np.zeros((2, 2, 4), np.uint8), 'rgb8', 'needs shape'),
        (np.zeros((2, 2), np.float32), 'mono8', 'needs dtype'),
        (np.zeros((2, 2), np.uint8), 'mono16', 'needs dtype'),
        (np.zeros((0, 2), np.uint8), 'mono8', 'empty image'),
    ],
)
def test_bad_arrays_raise_a_clear_error(array, encoding, needle):
    with pytest.raises(ImageConversionError, match=needle):
        numpy_to_image(array, encoding)


def test_to_mono8_reduces_each_encoding():
    np.testing.assert_array_equal(
        to_mono8(np.array([[0x1234, 0xFF00]], np.uint16), 'mono16'), [[0x12, 0xFF]]
    )
    blue_bgr = np.array([[[255, 0, 0]]], np.uint8)
    assert to_mono8(blue_bgr, 'bgr8')[0, 0] == round(0.114 * 255)
    assert to_mono8(blue_bgr[..., ::-1].copy(), 'rgb8')[0, 0] == round(0.114 * 255)
    white = np.full((1, 2, 3), 255, np.uint8)
    assert to_mono8(white, 'rgb8').tolist() == [[255, 255]]

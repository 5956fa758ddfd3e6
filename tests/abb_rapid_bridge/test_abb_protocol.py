"""Codec: byte-exact frames for every command and reply, round trips, units."""

import math
import struct

import numpy as np
import pytest
from abb_rapid_bridge.protocol import Command, ProtocolError
from hypothesis import given
from hypothesis import strategies as st

from abb_rapid_bridge import protocol

# Byte-exact expectations written out by hand (big-endian uint16 code, float32 values).
POSE = (100.0, -20.5, 300.25, 1.0, 0.0, 0.0, 0.0)
EXPECTED_REQUESTS = [
    (Command.INFO, (), b'\x00\x00'),
    (
        Command.MOVE_JOINTS,
        (0, 10, -20, 30.5, 90, -400),
        b'\x00\x01' + b''.join(struct.pack('>f', v) for v in (0, 10, -20, 30.5, 90, -400)),
    ),
    (
        Command.MOVE_LINEAR,
        POSE,
        b'\x00\x02' + bytes.fromhex('42c80000c1a40000439620003f800000000000000000000000000000'),
    ),
    (Command.MOVE_CIRCULAR, POSE + POSE, b'\x00\x03' + struct.pack('>14f', *(POSE + POSE))),
    (
        Command.SET_TCP,
        (0, 0, 95, 1, 0, 0, 0),
        b'\x00\x04' + struct.pack('>7f', 0, 0, 95, 1, 0, 0, 0),
    ),
    (Command.SET_WORK_OBJECT, POSE, b'\x00\x05' + struct.pack('>7f', *POSE)),
    (Command.SET_SPEED, (20.0, 30.0), b'\x00\x06' + bytes.fromhex('41a0000041f00000')),
    (
        Command.SET_ZONE,
        (1, 0.3, 0.3, 0.03),
        b'\x00\x07' + b'\x00\x01' + struct.pack('>3f', 0.3, 0.3, 0.03),
    ),
    (Command.GET_JOINTS, (), b'\x00\x08'),
    (Command.GET_POSE, (), b'\x00\x09'),
    (Command.CLOSE, (), b'\x00\x63'),
]


@pytest.mark.parametrize(
    'code, values, expected', EXPECTED_REQUESTS, ids=lambda x: getattr(x, 'name', None)
)
def test_request_frames_are_byte_exact_and_round_trip(code, values, expected):
    frame = protocol.encode_request(code, values)
    assert frame == expected
    assert len(frame) == 2 + protocol.request_body_size(code)
    decoded_code, decoded = protocol.decode_request(frame)
    assert decoded_code == code
    np.testing.assert_allclose(decoded, values, rtol=1e-6, atol=1e-7)


def test_every_command_code_is_covered():
    assert {c for c, _, _ in EXPECTED_REQUESTS} == set(Command)
    assert sorted(int(c) for c in Command) == [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 99]


@pytest.mark.parametrize('code', [c for c in Command if c != Command.CLOSE])
def test_nack_is_the_ack_alone(code):
    assert protocol.encode_reply(code, ok=False) == b'\x00\x00'
    assert protocol.decode_ack(b'\x00\x00') is False


def test_reply_frames_are_byte_exact():
    assert protocol.encode_reply(Command.MOVE_LINEAR) == b'\x00\x01'
    joints = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
    assert protocol.encode_reply(Command.GET_JOINTS, values=joints) == b'\x00\x01' + struct.pack(
        '>6f', *joints
    )
    assert protocol.encode_reply(Command.GET_POSE, values=POSE) == b'\x00\x01' + struct.pack(
        '>7f', *POSE
    )
    assert protocol.encode_reply(Command.INFO, text='IRB 120') == b'\x00\x01IRB 120\n'
    with pytest.raises(ProtocolError, match='no reply'):
        protocol.encode_reply(Command.CLOSE)


def test_reply_payload_decoding_and_sizes():
    assert protocol.reply_payload_size(Command.GET_POSE) == 28
    assert protocol.reply_payload_size(Command.GET_JOINTS) == 24
    assert protocol.reply_payload_size(Command.MOVE_LINEAR) == 0
    frame = protocol.encode_reply(Command.GET_POSE, values=POSE)
    assert protocol.decode_ack(frame[:2]) is True
    np.testing.assert_allclose(
        protocol.decode_payload(Command.GET_POSE, frame[2:]), POSE, rtol=1e-6
    )
    assert protocol.decode_info(b'abc\n') == 'abc'
    assert protocol.decode_info(b'no terminator') == 'no terminator'


@pytest.mark.parametrize(
    'bad, match',
    [(b'\xbe\xef', 'garbage ack'), (b'\x00', 'ack must be 2 bytes'), (b'\x00\x02', 'garbage ack')],
)
def test_bad_acks_are_protocol_errors(bad, match):
    with pytest.raises(ProtocolError, match=match):
        protocol.decode_ack(bad)


def test_bad_frames_are_refused_with_reasons():
    with pytest.raises(ProtocolError, match='unknown command code 42'):
        protocol.request_body_size(42)
    with pytest.raises(ProtocolError, match='takes 7 values, got 6'):
        protocol.encode_request(Command.MOVE_LINEAR, POSE[:6])
    with pytest.raises(ProtocolError, match='non-finite'):
        protocol.encode_request(Command.MOVE_LINEAR, (math.nan,) + POSE[1:])
    with pytest.raises(ProtocolError, match='fine flag'):
        protocol.encode_request(Command.SET_ZONE, (2, 0, 0, 0))
    with pytest.raises(ProtocolError, match='expected 30'):
        protocol.decode_request(b'\x00\x02' + b'\x00' * 10)
    with pytest.raises(ProtocolError, match='non-finite'):
        protocol.decode_payload(Command.GET_POSE, struct.pack('>7f', math.nan, 0, 0, 1, 0, 0, 0))
    with pytest.raises(ProtocolError, match='not ASCII'):
        protocol.decode_info(b'\xff\xfe')
    with pytest.raises(ProtocolError, match='control characters'):
        protocol.decode_info(b'a\x00b')


finite = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False, width=32)


@given(st.lists(finite, min_size=7, max_size=7))
def test_pose_requests_round_trip_exactly_in_float32(values):
    code, decoded = protocol.decode_request(protocol.encode_request(Command.MOVE_LINEAR, values))
    assert code == Command.MOVE_LINEAR
    assert list(decoded) == values  # float32-representable values survive bit for bit


def test_units_are_explicit():
    wire = protocol.pose_to_wire([0.1, -0.02, 0.3], [1, 0, 0, 0])
    assert wire == pytest.approx((100.0, -20.0, 300.0, 1.0, 0.0, 0.0, 0.0))
    position, quaternion = protocol.pose_from_wire(wire)
    np.testing.assert_allclose(position, [0.1, -0.02, 0.3])
    np.testing.assert_allclose(quaternion, [1, 0, 0, 0])
    assert protocol.speed_to_wire(0.02, math.pi) == pytest.approx((20.0, 180.0))
    assert protocol.speed_from_wire(20.0, 180.0) == pytest.approx((0.02, math.pi))
    assert protocol.joints_to_wire([math.pi / 2] * 6) == pytest.approx((90.0,) * 6)
    np.testing.assert_allclose(protocol.joints_from_wire([90.0] * 6), [math.pi / 2] * 6)

"""The TacTip labs' RAPID socket protocol: frames, codes and units, ROS-free.

TCP, big-endian. A request is a uint16 command code followed by float32
parameters; a reply is a uint16 ack (1 ok, 0 error) followed by the payload.
A NACK is the ack alone (the lab's server sends no payload with it), so the
ack decides how many more bytes to read. Every reply has a known length except
the info text (code 0); our servers end it with a newline and the client also
copes with servers that do not (see client.RapidClient.info).

Units on the wire: millimetres, degrees, quaternions (qw, qx, qy, qz).
ROS side: metres, radians. The conversions below are the only place they meet.
"""

from __future__ import annotations

import math
import struct
from enum import IntEnum

import numpy as np


class Command(IntEnum):
    INFO = 0
    MOVE_JOINTS = 1
    MOVE_LINEAR = 2
    MOVE_CIRCULAR = 3
    SET_TCP = 4
    SET_WORK_OBJECT = 5
    SET_SPEED = 6
    SET_ZONE = 7
    GET_JOINTS = 8
    GET_POSE = 9
    CLOSE = 99


ACK_ERROR = 0
ACK_OK = 1

#: struct format of each request's parameters (after the uint16 code).
REQUEST_FORMATS = {
    Command.INFO: '',
    Command.MOVE_JOINTS: '6f',  # j1..j6, deg
    Command.MOVE_LINEAR: '7f',  # x, y, z mm, qw, qx, qy, qz
    Command.MOVE_CIRCULAR: '14f',  # via pose, end pose
    Command.SET_TCP: '7f',  # tool frame in the flange frame
    Command.SET_WORK_OBJECT: '7f',  # object frame in the user frame
    Command.SET_SPEED: '2f',  # linear mm/s, angular deg/s
    Command.SET_ZONE: 'H3f',  # fine flag, pzone_tcp mm, pzone_ori mm, zone_ori deg
    Command.GET_JOINTS: '',
    Command.GET_POSE: '',
    Command.CLOSE: '',
}

#: struct format of each successful reply's payload (after the uint16 ack); INFO is text.
REPLY_FORMATS = {code: '' for code in Command}
REPLY_FORMATS[Command.GET_JOINTS] = '6f'
REPLY_FORMATS[Command.GET_POSE] = '7f'

#: Commands the server answers only when the motion has finished (fine point).
MOTION_COMMANDS = frozenset({Command.MOVE_JOINTS, Command.MOVE_LINEAR, Command.MOVE_CIRCULAR})

#: Longest info text we accept (a RAPID rawbytes buffer holds 1024 bytes, 2 are the ack).
MAX_INFO_BYTES = 1022
INFO_TERMINATOR = b'\n'

_CODE = struct.Struct('>H')
ACK_SIZE = _CODE.size
#: The whole reply to a refused or failed command.
NACK_FRAME = _CODE.pack(ACK_ERROR)


class ProtocolError(ValueError):
    """Bytes or values that are not a valid frame of this protocol; the text says why."""


def decode_code(data: bytes) -> int:
    """The raw uint16 command code at the start of a request (not checked)."""
    return _CODE.unpack_from(data)[0]


def request_body_size(code: int) -> int:
    """Bytes of parameters that follow a request's code; ProtocolError for an unknown code."""
    try:
        return struct.calcsize('>' + REQUEST_FORMATS[Command(code)])
    except ValueError:
        raise ProtocolError(f'unknown command code {code}') from None


def reply_payload_size(code: Command) -> int:
    """Bytes after the ack of a successful reply (INFO: variable, returns 0)."""
    return struct.calcsize('>' + REPLY_FORMATS[Command(code)])


def _value_count(fmt: str) -> int:
    return len(struct.unpack('>' + fmt, bytes(struct.calcsize('>' + fmt))))


def _check_values(code: Command, values, expected: int) -> list:
    values = list(values)
    if len(values) != expected:
        raise ProtocolError(f'{code.name} takes {expected} values, got {len(values)}')
    for v in values:
        if not math.isfinite(float(v)):
            raise ProtocolError(f'{code.name}: non-finite value in {values}')
    return values


def encode_request(code, values=()) -> bytes:
    """Frame a request. SET_ZONE's first value is the fine flag (0 or 1)."""
    code = Command(code)
    fmt = REQUEST_FORMATS[code]
    values = _check_values(code, values, _value_count(fmt))
    if code == Command.SET_ZONE:
        if values[0] not in (0, 1):
            raise ProtocolError(f'SET_ZONE fine flag must be 0 or 1, got {values[0]}')
        values[0] = int(values[0])
    return _CODE.pack(int(code)) + struct.pack('>' + fmt, *values)


def decode_request(frame: bytes) -> tuple[Command, tuple]:
    """Split one whole request frame into (code, values)."""
    if len(frame) < ACK_SIZE:
        raise ProtocolError(f'request of {len(frame)} bytes has no command code')
    (raw,) = _CODE.unpack_from(frame)
    size = request_body_size(raw)
    code = Command(raw)
    if len(frame) != ACK_SIZE + size:
        raise ProtocolError(
            f'{code.name} request is {len(frame)} bytes, expected {ACK_SIZE + size}'
        )
    return code, struct.unpack_from('>' + REQUEST_FORMATS[code], frame, ACK_SIZE)


def encode_reply(code, ok: bool = True, values=(), text: str = '') -> bytes:
    """Frame a reply: the ack, then (when ok) the payload or the info text plus newline."""
    code = Command(code)
    if code == Command.CLOSE:
        raise ProtocolError('CLOSE has no reply')
    if not ok:
        return NACK_FRAME
    if code == Command.INFO:
        data = text.encode('ascii') + INFO_TERMINATOR
        if len(data) > MAX_INFO_BYTES:
            raise ProtocolError(f'info text of {len(data)} bytes exceeds {MAX_INFO_BYTES}')
        return _CODE.pack(ACK_OK) + data
    fmt = REPLY_FORMATS[code]
    values = _check_values(code, values, _value_count(fmt))
    return _CODE.pack(ACK_OK) + struct.pack('>' + fmt, *values)


def decode_ack(data: bytes) -> bool:
    """True for OK, False for a NACK; ProtocolError for anything else."""
    if len(data) != ACK_SIZE:
        raise ProtocolError(f'ack must be {ACK_SIZE} bytes, got {len(data)}')
    (ack,) = _CODE.unpack(data)
    if ack not in (ACK_OK, ACK_ERROR):
        raise ProtocolError(f'garbage ack value 0x{ack:04x} (expected 0 or 1)')
    return ack == ACK_OK


def decode_payload(code, data: bytes) -> tuple:
    """Values of a successful reply's payload; ProtocolError for wrong size or non-finite
    values."""
    code = Command(code)
    fmt = REPLY_FORMATS[code]
    if len(data) != struct.calcsize('>' + fmt):
        raise ProtocolError(
            f'{code.name} payload is {len(data)} bytes, expected {struct.calcsize(">" + fmt)}'
        )
    values = struct.unpack('>' + fmt, data)
    if not all(math.isfinite(v) for v in values):
        raise ProtocolError(f'{code.name} reply has non-finite values {values}')
    return values


def decode_info(data: bytes) -> str:
    """The info text without its terminator; ProtocolError when it is not printable ASCII."""
    text = data[:-1] if data.endswith(INFO_TERMINATOR) else data
    try:
        decoded = text.decode('ascii')
    except UnicodeDecodeError:
        raise ProtocolError(f'info reply is not ASCII: {data[:40]!r}') from None
    if not decoded.isprintable():
        raise ProtocolError(f'info reply has control characters: {data[:40]!r}')
    return decoded


# ---- units: the only place where wire (mm, deg) meets ROS (m, rad) ----

MM_PER_M = 1000.0


def pose_to_wire(position_m, quaternion_wxyz) -> tuple:
    """(x, y, z) metres + (w, x, y, z) -> wire pose (x, y, z mm, qw, qx, qy, qz)."""
    p = np.asarray(position_m, dtype=float).reshape(3) * MM_PER_M
    q = np.asarray(quaternion_wxyz, dtype=float).reshape(4)
    return tuple(float(v) for v in (*p, *q))


def pose_from_wire(values) -> tuple[np.ndarray, np.ndarray]:
    """Wire pose (mm, qw..qz) -> (position metres, quaternion w, x, y, z)."""
    values = np.asarray(values, dtype=float).reshape(7)
    return values[:3] / MM_PER_M, values[3:].copy()


def speed_to_wire(linear_m_s: float, angular_rad_s: float) -> tuple[float, float]:
    """(m/s, rad/s) -> SET_SPEED values (mm/s, deg/s)."""
    return float(linear_m_s) * MM_PER_M, math.degrees(float(angular_rad_s))


def speed_from_wire(linear_mm_s: float, angular_deg_s: float) -> tuple[float, float]:
    return float(linear_mm_s) / MM_PER_M, math.radians(float(angular_deg_s))


def joints_to_wire(joints_rad) -> tuple:
    return tuple(math.degrees(float(j)) for j in joints_rad)


def joints_from_wire(joints_deg) -> np.ndarray:
    return np.radians(np.asarray(joints_deg, dtype=float))

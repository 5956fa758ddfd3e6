"""Small conversions every package needs, written once: message stamps, yaw from a quaternion,
float32[] message fields from numpy. ROS-free (stamps are any object with ``sec`` and
``nanosec``; ``ns_to_stamp`` builds a builtin_interfaces/Time).
"""

from __future__ import annotations

import array
import math

import numpy as np

NS_PER_S = 1_000_000_000


def stamp_to_ns(stamp) -> int:
    """A header stamp (``sec``, ``nanosec``) as integer nanoseconds."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def stamp_to_s(stamp) -> float:
    """A header stamp as float seconds."""
    return int(stamp.sec) + int(stamp.nanosec) * 1e-9


def ns_to_stamp(ns: int):
    """builtin_interfaces/Time of integer nanoseconds (>= 0)."""
    from builtin_interfaces.msg import Time

    return Time(sec=int(ns // NS_PER_S), nanosec=int(ns % NS_PER_S))


def yaw_and_tilt(w: float, x: float, y: float, z: float) -> tuple[float, float]:
    """(yaw, tilt) of a quaternion, radians: the ZYX rotation about z in (-pi, pi], and the
    angle between the rotated z axis and z in [0, pi]. ValueError for a zero or non-finite one.
    """
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(norm) or norm < 1e-9:
        raise ValueError(f'quaternion ({w}, {x}, {y}, {z}) has no rotation')
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    axis_z = 1.0 - 2.0 * (x * x + y * y)  # z component of the rotated z axis
    return yaw, math.acos(max(-1.0, min(1.0, axis_z)))


def yaw_of(orientation) -> float:
    """Yaw (rad) of a geometry_msgs/Quaternion-like object (``w``, ``x``, ``y``, ``z``)."""
    return yaw_and_tilt(orientation.w, orientation.x, orientation.y, orientation.z)[0]


def float32_array(values) -> array.array:
    """A float32[] message field from numpy (any shape, flattened) without a Python loop."""
    out = array.array('f')
    out.frombytes(np.ascontiguousarray(values, dtype=np.float32).tobytes())
    return out

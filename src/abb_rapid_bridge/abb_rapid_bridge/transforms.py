"""Rigid transforms with quaternions in the wire order (w, x, y, z), ROS-free.

RAPID's ``orient`` is (q1, q2, q3, q4) = (w, x, y, z), so everything here uses
that order; only the ROS message mapping (geometry_msgs x, y, z, w) reorders.
Orientation convention of the sensor (docs/abb_rapid_bridge.md): a sensor
standing vertically over the plate has a pure yaw quaternion about the work
frame's z axis (tool z points from the tip back into the sensor, i.e. up).
"""

from __future__ import annotations

import math

import numpy as np
from tactile_common.conversions import yaw_and_tilt

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def normalize(q) -> np.ndarray:
    """Unit quaternion with w >= 0 (one sign per rotation); ValueError on a zero or non-finite
    one."""
    q = np.asarray(q, dtype=float)
    norm = float(np.linalg.norm(q))
    if q.shape != (4,) or not math.isfinite(norm) or norm < 1e-9:
        raise ValueError(f'not a usable quaternion: {q.tolist()}')
    q = q / norm
    return -q if q[0] < 0 else q


def multiply(a, b) -> np.ndarray:
    """Hamilton product a*b (apply b, then a)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def conjugate(q) -> np.ndarray:
    return np.array([q[0], -q[1], -q[2], -q[3]])


def rotate(q, v) -> np.ndarray:
    """Rotate vector v by unit quaternion q."""
    p = np.concatenate([[0.0], np.asarray(v, dtype=float)])
    return multiply(multiply(q, p), conjugate(q))[1:]


def from_yaw(theta: float) -> np.ndarray:
    return np.array([math.cos(theta / 2.0), 0.0, 0.0, math.sin(theta / 2.0)])


def yaw_of(q) -> float:
    """Rotation about the work z axis (ZYX yaw), radians in (-pi, pi]."""
    return yaw_and_tilt(*normalize(q))[0]


def tilt_of(q) -> float:
    """Angle between the rotated z axis and the work z axis, radians in [0, pi]."""
    return yaw_and_tilt(*normalize(q))[1]


def angle_between(a, b) -> float:
    """Smallest rotation angle taking a to b, radians in [0, pi]."""
    dot = abs(float(np.dot(normalize(a), normalize(b))))
    return 2.0 * math.acos(min(1.0, dot))


def slerp(a, b, s: float) -> np.ndarray:
    """Spherical interpolation from a (s=0) to b (s=1), shortest way."""
    a, b = normalize(a), normalize(b)
    dot = float(np.dot(a, b))
    if dot < 0.0:
        b, dot = -b, -dot
    if dot > 0.9995:
        return normalize(a + s * (b - a))
    omega = math.acos(dot)
    return normalize((math.sin((1.0 - s) * omega) * a + math.sin(s * omega) * b) / math.sin(omega))


class Frame:
    """A rigid transform: position (metres) and unit quaternion (w, x, y, z)."""

    __slots__ = ('position', 'quaternion')

    def __init__(self, position=(0.0, 0.0, 0.0), quaternion=IDENTITY):
        self.position = np.asarray(position, dtype=float).reshape(3)
        self.quaternion = normalize(quaternion)

    def __mul__(self, other: Frame) -> Frame:
        return Frame(
            self.position + rotate(self.quaternion, other.position),
            multiply(self.quaternion, other.quaternion),
        )

    def inverse(self) -> Frame:
        inv_q = conjugate(self.quaternion)
        return Frame(-rotate(inv_q, self.position), inv_q)

    def __repr__(self):
        return f'Frame(position={self.position.tolist()}, quaternion={self.quaternion.tolist()})'

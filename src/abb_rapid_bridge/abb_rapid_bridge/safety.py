"""Limits every commanded pose and speed is checked against before a byte is sent. ROS-free, SI
units."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import transforms

#: Slack for float round-off when a pose sits exactly on a limit (1 micrometre, 1 microradian).
EPS = 1e-6


class LimitViolation(ValueError):
    """A pose or speed outside the configured limits; the text says which and by how much."""


@dataclass(frozen=True)
class Limits:
    """Workspace box (work frame, m), tool orientation limits (rad), speed limits (m/s, rad/s)."""

    box: tuple  # xmin, xmax, ymin, ymax, zmin, zmax
    max_tilt: float  # largest angle between the tool z axis and the work z axis
    yaw_min: float
    yaw_max: float
    max_speed: float
    max_angular_speed: float

    def __post_init__(self):
        box = tuple(float(v) for v in self.box)
        if len(box) != 6 or not all(math.isfinite(v) for v in box):
            raise ValueError(
                'workspace box needs 6 finite numbers (xmin, xmax, ymin, ymax, zmin, zmax), got '
                f'{self.box}'
            )
        if not (box[0] < box[1] and box[2] < box[3] and box[4] < box[5]):
            raise ValueError(f'workspace box needs xmin<xmax, ymin<ymax, zmin<zmax, got {box}')
        object.__setattr__(self, 'box', box)
        if not 0 <= self.max_tilt < math.pi / 2:
            raise ValueError(f'max_tilt must be in [0, pi/2) rad, got {self.max_tilt}')
        if not (-math.pi <= self.yaw_min < self.yaw_max <= math.pi):
            raise ValueError(
                f'yaw limits need -pi <= yaw_min < yaw_max <= pi, got [{self.yaw_min}, '
                f'{self.yaw_max}]'
            )
        if not (self.max_speed > 0 and self.max_angular_speed > 0):
            raise ValueError('max_speed and max_angular_speed must be > 0')

    def check_pose(self, position, quaternion, what: str = 'pose') -> None:
        """LimitViolation unless the TCP pose lies in the box with an allowed orientation."""
        p = np.asarray(position, dtype=float).reshape(3)
        if not np.all(np.isfinite(p)):
            raise LimitViolation(f'{what}: position is not finite: {p.tolist()}')
        try:
            q = transforms.normalize(quaternion)
        except ValueError as error:
            raise LimitViolation(f'{what}: {error}') from None
        if abs(float(np.linalg.norm(np.asarray(quaternion, dtype=float))) - 1.0) > 1e-3:
            raise LimitViolation(
                f'{what}: quaternion is not unit length (norm {np.linalg.norm(quaternion):.4f})'
            )
        for axis, value, lo, hi in zip('xyz', p, self.box[0::2], self.box[1::2], strict=True):
            if not lo - EPS <= value <= hi + EPS:
                raise LimitViolation(
                    f'{what}: {axis} = {value * 1000:.1f} mm is outside the workspace '
                    f'[{lo * 1000:.1f}, {hi * 1000:.1f}] mm'
                )
        tilt = transforms.tilt_of(q)
        if tilt > self.max_tilt + EPS:
            raise LimitViolation(
                f'{what}: tool tilt {math.degrees(tilt):.2f} deg exceeds the limit '
                f'{math.degrees(self.max_tilt):.2f} deg'
            )
        yaw = transforms.yaw_of(q)
        if not self.yaw_min - EPS <= yaw <= self.yaw_max + EPS:
            raise LimitViolation(
                f'{what}: yaw {math.degrees(yaw):.1f} deg is outside '
                f'[{math.degrees(self.yaw_min):.1f}, {math.degrees(self.yaw_max):.1f}] deg'
            )

    def check_speed(self, linear: float, angular: float) -> None:
        if not (math.isfinite(linear) and linear > 0):
            raise LimitViolation(f'speed {linear} m/s must be > 0')
        if linear > self.max_speed + EPS:
            raise LimitViolation(
                f'speed {linear * 1000:.1f} mm/s exceeds the limit {self.max_speed * 1000:.1f} '
                'mm/s'
            )
        if not (math.isfinite(angular) and 0 < angular <= self.max_angular_speed + EPS):
            raise LimitViolation(
                f'angular speed {math.degrees(angular):.1f} deg/s outside '
                f'(0, {math.degrees(self.max_angular_speed):.1f}] deg/s'
            )

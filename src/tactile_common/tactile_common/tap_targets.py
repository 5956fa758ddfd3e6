"""Where a tap may go and whether a failed one is worth asking again (ROS-free).

Shared by everything that sends taps to the bridge from a plan (the sequential decision,
``collect``): a target is checked against ``TargetLimits`` (work-frame box, yaw limits, the
stimulus block) before it is sent, so a target outside them never is; the bridge checks
its own limits again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Pose2D:
    """A tap pose in the work frame: x, y (m), yaw theta (rad)."""

    x: float
    y: float
    theta: float

    def moved(self, dx_mm: float, dtheta_deg: float) -> Pose2D:
        return Pose2D(self.x + dx_mm * 1e-3, self.y, self.theta + math.radians(dtheta_deg))


@dataclass(frozen=True)
class TargetLimits:
    """Where the decision may send the sensor: work-frame box (m), yaw (rad), blocks in x (m)."""

    workspace: tuple  # x_lo, x_hi, y_lo, y_hi
    yaw_limits: tuple  # lo, hi
    blocks: tuple  # ((x_lo, x_hi), ...): the stimulus blocks of the plate

    def block_of(self, x: float) -> tuple | None:
        for lo, hi in self.blocks:
            if lo <= x <= hi:
                return (lo, hi)
        return None

    def refusal(self, pose: Pose2D, block: tuple | None = None) -> str | None:
        """Why ``pose`` may not be tapped (None when it may)."""
        x_lo, x_hi, y_lo, y_hi = self.workspace
        if not (x_lo <= pose.x <= x_hi and y_lo <= pose.y <= y_hi):
            return (
                f'({pose.x * 1e3:.1f}, {pose.y * 1e3:.1f}) mm is outside the workspace x '
                f'[{x_lo * 1e3:.0f}, {x_hi * 1e3:.0f}], y [{y_lo * 1e3:.0f}, {y_hi * 1e3:.0f}] mm'
            )
        if not self.yaw_limits[0] <= pose.theta <= self.yaw_limits[1]:
            lo, hi = (math.degrees(v) for v in self.yaw_limits)
            return f'yaw {math.degrees(pose.theta):.1f} deg is outside [{lo:.0f}, {hi:.0f}] deg'
        inside = self.block_of(pose.x) if block is None else block
        if inside is None or not inside[0] <= pose.x <= inside[1]:
            return f'x {pose.x * 1e3:.1f} mm is outside the stimulus block'
        return None


#: Refusals that pass: the bridge is reconnecting (pose unknown) or still busy.
TRANSIENT_REFUSALS = ('current pose unknown', 'busy')


def retryable(message: str) -> bool:
    """Whether a failed tap may succeed if asked again; a refusal on the limits would not."""
    if not message.startswith('refused'):
        return True
    return any(reason in message for reason in TRANSIENT_REFUSALS)

"""The bridge's logic, ROS-free: checked moves, the tap sequence, reconnects with backoff.

Safety rules (docs/abb_rapid_bridge.md):
- every pose of a move or a whole tap is checked against the Limits before
  the first byte of it is sent, and so is the pose the arm starts from;
- a move whose reply does not arrive is never re-sent: the connection is
  dropped, the failure reported, and the pose is unknown (no further moves)
  until a reconnect has read it again;
- only reconnects are automatic, with exponential backoff.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import numpy as np
from tactile_common.tap_phase import AT_DEPTH, DONE, FAILED, STARTED

from . import client as rc
from . import protocol, transforms
from .safety import Limits, LimitViolation
from .transforms import Frame

# Tap phases: the values of tactile_msgs/TapEvent's constants (tested to match).


class MotionFailed(RuntimeError):
    """A move was refused by the controller or interrupted; the text says why."""


@dataclass(frozen=True)
class TapGoal:
    """Work frame, metres and radians (tactile_msgs/action/Tap goal)."""

    x: float
    y: float
    theta: float
    depth: float
    approach_height: float


@dataclass(frozen=True)
class TapSettings:
    surface_z: float = 0.010  # stimulus crest height in the work frame
    clearance: float = 0.005  # height above the crest for moves between taps
    max_depth: float = 0.005  # deepest indentation a goal may ask for
    settle: float = 0.1  # seconds at depth before AT_DEPTH (gel and camera pipeline settle)
    dwell: float = 0.25  # seconds after AT_DEPTH while frames are taken
    tap_speed: float = 0.010  # m/s for approach, press and retract
    travel_speed: float = 0.020  # m/s for moves at clearance height

    def __post_init__(self):
        for name in ('clearance', 'max_depth', 'settle', 'dwell', 'tap_speed', 'travel_speed'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f'{name} must be >= 0, got {value}')
        if self.tap_speed <= 0 or self.travel_speed <= 0:
            raise ValueError('tap_speed and travel_speed must be > 0')


@dataclass
class TapOutcome:
    success: bool
    cancelled: bool
    message: str


class RobotBridge:
    """One controller connection plus the rules for using it. Thread-safe."""

    def __init__(
        self,
        client: rc.RapidClient,
        limits: Limits,
        default_speed: float = 0.020,
        angular_speed: float = 1.0,
        motion_timeout_margin: float = 1.5,
        reconnect_initial_s: float = 0.5,
        reconnect_max_s: float = 5.0,
        tool: Frame | None = None,
        work_object: Frame | None = None,
        clock=time.monotonic,
        wait=None,
    ):
        if not 0 < reconnect_initial_s <= reconnect_max_s:
            raise ValueError('need 0 < reconnect_initial_s <= reconnect_max_s')
        self.client = client
        self.angular_speed = angular_speed
        self.configure_motion(limits, default_speed, angular_speed, motion_timeout_margin)
        self.reconnect_initial_s = reconnect_initial_s
        self.reconnect_max_s = reconnect_max_s
        self.tool, self.work_object = tool, work_object
        self._clock = clock  # wall: reconnect backoff against a TCP peer
        # wait(seconds, cancel) -> True if cancelled: the settle and dwell, on the rig's time
        self._wait = wait or (lambda seconds, cancel: cancel.wait(seconds))
        self._io = threading.Lock()
        self._wire_speed = None
        self._pose: Frame | None = None
        self.pose_time = None
        self.info = ''
        self.last_error = ''
        self.connects = 0
        self.connect_attempts = 0
        self.connection_losses = 0
        #: When the connection was lost (None while connected or before the first connect) and
        #: how long the last loss lasted until a reconnect (s; None before any).
        self.lost_at: float | None = None
        self.last_outage_s: float | None = None
        self.moves = 0
        self._backoff = reconnect_initial_s
        self._next_attempt = 0.0

    # ---- connection ----

    @property
    def connected(self) -> bool:
        return self.client.connected

    @property
    def pose(self) -> Frame | None:
        """Last pose read from (or reached on) the controller; None when unknown."""
        return self._pose

    def connect(self) -> None:
        """Connect, identify, set fine zone and default speed (and frames if configured), read the
        pose."""
        with self._io:
            # A new connection may reach a restarted controller: never trust the speed sent before.
            self._wire_speed = None
            try:
                self.client.connect()
                self.info = self.client.info()
                self.client.set_zone(True)
                self._set_speed(self.default_speed)
                if self.tool is not None:
                    self.client.set_tcp(
                        protocol.pose_to_wire(self.tool.position, self.tool.quaternion)
                    )
                if self.work_object is not None:
                    self.client.set_work_object(
                        protocol.pose_to_wire(
                            self.work_object.position, self.work_object.quaternion
                        )
                    )
                self._read_pose()
            except rc.RapidError as error:
                self.client.close(send_close=False)
                self._pose = None
                self.last_error = f'connect failed: {error}'
                raise
        self.connects += 1
        if self.lost_at is not None:
            self.last_outage_s = self._clock() - self.lost_at
            self.lost_at = None
        self._backoff = self.reconnect_initial_s

    def outage_s(self) -> float | None:
        """Seconds since the connection was lost, while it is; else None."""
        return None if self.lost_at is None else self._clock() - self.lost_at

    def maybe_reconnect(self) -> bool:
        """When disconnected and the backoff has passed, try once; True on success."""
        if self.connected or self._clock() < self._next_attempt:
            return False
        self.connect_attempts += 1
        try:
            self.connect()
            return True
        except rc.RapidError:
            self._next_attempt = self._clock() + self._backoff
            self._backoff = min(self._backoff * 2.0, self.reconnect_max_s)
            return False

    def close(self) -> None:
        with self._io:
            self.client.close()
            self._pose = None
            self._wire_speed = None

    def _lost(self, error: Exception) -> None:
        self.client.close(send_close=False)
        self._pose = None
        self._wire_speed = None
        self.connection_losses += 1
        self.lost_at = self._clock()
        self.last_error = str(error)
        self._next_attempt = 0.0  # first reconnect attempt right away, then back off

    # ---- reading ----

    def _read_pose(self) -> Frame:
        position, quaternion = protocol.pose_from_wire(self.client.get_pose())
        self._pose = Frame(position, quaternion)
        self.pose_time = self._clock()
        return self._pose

    def poll_pose(self) -> Frame | None:
        """Read the pose when the connection is idle; None while busy or disconnected."""
        if not self.connected or not self._io.acquire(blocking=False):
            return None
        try:
            return self._read_pose()
        except rc.Nack as error:
            self.last_error = f'GET_POSE refused: {error}'
            return None
        except rc.RapidError as error:
            self._lost(error)
            return None
        finally:
            self._io.release()

    # ---- moving ----

    def configure_motion(
        self,
        limits: Limits,
        default_speed: float,
        angular_speed: float,
        motion_timeout_margin: float,
    ) -> None:
        """Put new limits and speeds in force; the next checked pose or move uses them.

        ValueError (nothing changed) when the speeds break the limits or the margin is < 1.
        """
        limits.check_speed(default_speed, angular_speed)
        if motion_timeout_margin < 1.0:
            raise ValueError(f'motion_timeout_margin must be >= 1, got {motion_timeout_margin}')
        if angular_speed != self.angular_speed:
            self._wire_speed = None  # SET_SPEED carries both: send it again with the next move
        self.limits = limits
        self.default_speed = default_speed
        self.angular_speed = angular_speed
        self.motion_timeout_margin = motion_timeout_margin

    def _set_speed(self, speed: float) -> None:
        if self._wire_speed != speed:
            self.client.set_speed(*protocol.speed_to_wire(speed, self.angular_speed))
            self._wire_speed = speed

    def check_move(self, target: Frame, speed: float, what: str = 'target') -> None:
        """LimitViolation or MotionFailed unless the move may be sent now."""
        self.limits.check_pose(target.position, target.quaternion, what)
        self.limits.check_speed(speed, self.angular_speed)
        current = self._pose
        if current is None:
            raise MotionFailed(
                'current pose unknown (not connected, or the last move did not finish); not moving'
            )
        try:
            self.limits.check_pose(current.position, current.quaternion, 'current pose')
        except LimitViolation as error:
            raise LimitViolation(
                f'{error}; bring the arm into the workspace by hand first'
            ) from None

    def move_to(self, target: Frame, speed: float | None = None, what: str = 'target') -> Frame:
        """One checked linear move to target (work frame); returns the pose read back at the fine
        point."""
        speed = self.default_speed if speed is None or speed == 0 else float(speed)
        with self._io:
            self.check_move(target, speed, what)
            return self._move_locked(target, speed, what)

    def _move_locked(self, target: Frame, speed: float, what: str) -> Frame:
        current = self._pose
        distance = float(np.linalg.norm(target.position - current.position))
        rotation = transforms.angle_between(current.quaternion, target.quaternion)
        expected = max(distance / speed, rotation / self.angular_speed)
        timeout = expected * self.motion_timeout_margin + self.client.reply_timeout
        wire = protocol.pose_to_wire(target.position, target.quaternion)
        try:
            self._set_speed(speed)
            self._pose = None  # unknown until the fine point is confirmed
            self.client.move_linear(wire, timeout=timeout)
            self.moves += 1
            return self._read_pose()
        except rc.Nack as error:
            self.last_error = f'controller refused the move to {what}: {error}'
            try:
                self._read_pose()
            except rc.RapidError as read_error:
                self._lost(read_error)
            raise MotionFailed(self.last_error) from None
        except rc.RapidError as error:
            self._lost(error)
            raise MotionFailed(
                f'connection lost during the move to {what} ({error}); the move is not retried, '
                f'the pose is re-read after reconnecting'
            ) from None

    # ---- tapping ----

    def plan_tap(self, goal: TapGoal, settings: TapSettings) -> list:
        """Waypoints (name, Frame, speed) of a tap, each checked against the limits."""
        for name in ('x', 'y', 'theta', 'depth', 'approach_height'):
            if not math.isfinite(getattr(goal, name)):
                raise LimitViolation(f'tap goal {name} is not finite')
        if not 0 <= goal.depth <= settings.max_depth + 1e-9:
            raise LimitViolation(
                f'tap depth {goal.depth * 1000:.2f} mm outside [0, '
                f'{settings.max_depth * 1000:.2f}] mm'
            )
        if goal.approach_height < 0:
            raise LimitViolation(
                f'approach height {goal.approach_height * 1000:.2f} mm must be >= 0'
            )
        q = transforms.from_yaw(goal.theta)
        z_travel = settings.surface_z + max(settings.clearance, goal.approach_height)

        def at(z):
            return Frame([goal.x, goal.y, z], q)

        plan = [
            ('travel', at(z_travel), settings.travel_speed),
            ('approach', at(settings.surface_z + goal.approach_height), settings.tap_speed),
            ('depth', at(settings.surface_z - goal.depth), settings.tap_speed),
            ('retract', at(settings.surface_z + goal.approach_height), settings.tap_speed),
            ('clear', at(z_travel), settings.tap_speed),
        ]
        for name, frame, speed in plan:
            self.limits.check_pose(frame.position, frame.quaternion, f'tap {name} pose')
            self.limits.check_speed(speed, self.angular_speed)
        return plan

    def tap(
        self, goal: TapGoal, settings: TapSettings, on_phase, cancel: threading.Event
    ) -> TapOutcome:
        """Approach, press, dwell (AT_DEPTH), retract. on_phase(phase, message) reports progress.

        Cancelling stops after the current move and retracts to clearance height.
        """
        try:
            with self._io:
                plan = self.plan_tap(goal, settings)
                self.check_move(plan[0][1], plan[0][2], 'tap travel pose')
        except (LimitViolation, MotionFailed) as error:
            on_phase(FAILED, f'refused: {error}')
            return TapOutcome(False, False, f'refused: {error}')
        on_phase(STARTED, '')
        reached = []
        try:
            for name, frame, speed in plan[:3]:
                if cancel.is_set():
                    return self._retract_cancelled(plan, reached, on_phase)
                with self._io:
                    self._move_locked(frame, speed, f'tap {name} pose')
                reached.append(name)
            if self._wait(settings.settle, cancel):
                return self._retract_cancelled(plan, reached, on_phase)
            on_phase(AT_DEPTH, '')
            self._wait(settings.dwell, cancel)
            for name, frame, speed in plan[3:]:
                with self._io:
                    self._move_locked(frame, speed, f'tap {name} pose')
        except MotionFailed as error:
            on_phase(FAILED, str(error))
            return TapOutcome(False, False, str(error))
        if cancel.is_set():
            on_phase(FAILED, 'cancelled during the dwell; retracted')
            return TapOutcome(False, True, 'cancelled during the dwell; retracted')
        on_phase(DONE, '')
        return TapOutcome(True, False, '')

    def _retract_cancelled(self, plan, reached, on_phase) -> TapOutcome:
        """Cancelled before the dwell: retrace the way up from wherever the tap got to."""
        way_up = {'depth': plan[3:], 'approach': plan[4:]}.get(reached[-1] if reached else '', [])
        message = 'cancelled before the dwell'
        try:
            for name, frame, speed in way_up:
                with self._io:
                    self._move_locked(frame, speed, f'tap {name} pose')
            if way_up:
                message += '; retracted'
        except MotionFailed as error:
            message += f'; retract failed: {error}'
        on_phase(FAILED, message)
        return TapOutcome(False, True, message)

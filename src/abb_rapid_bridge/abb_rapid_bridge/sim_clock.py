"""Simulated time for the simulated rig, ROS-free: the clock and what advances it.

The simulated controller owns the rig's time (``sim_speed``): its arm moves on a
``SimClock`` and a ``ClockDriver`` steps that clock, the node publishing every step on
``/clock``. Every other node runs with ``use_sim_time``.

How the driver steps (design, docs/sim_tactip.md "Simulated time"):

- While the arm is still, one camera frame period per step, and the next step only once the
  frame of this one has been had (``wait_frame``: the tracker's output for it, or a wall
  timeout): a lock-step, so no frame a tap needs is skipped however fast time runs.
- While the arm moves no step waits for frames (no tap uses frames of a moving arm; the camera
  renders what it can): at ``--speed max`` steps of up to ``motion_step`` seconds, the last one
  landing on the move's end; at a finite speed frame periods paced to N x the wall clock, so a
  move never takes more wall time than its simulated time / N (the bridge's TCP timeouts are
  wall-clock).
- At ``--speed max``, when a move has ended, up to ``handoff_s`` of wall time for the next
  command (the bridge's next move comes within a TCP round trip) before time goes on: no
  simulated time passes between back-to-back moves, and no frame is waited on for them.
- A finite speed N paces the steps to N x the wall clock; when the graph falls behind (a frame
  not had in time) the pace restarts from there, so time slows down and never jumps ahead.
"""

from __future__ import annotations

import math
import threading
import time


def parse_speed(text) -> float:
    """'' or 'off' -> 0.0 (wall clock), 'max' -> inf, 'N' -> N (> 0); ValueError otherwise."""
    value = str(text).strip().lower()
    if value in ('', 'off'):
        return 0.0
    if value == 'max':
        return math.inf
    try:
        speed = float(value)
    except ValueError:
        speed = math.nan
    if not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"sim speed must be 'max', a number > 0 or '' (off), got {text!r}")
    return speed


class WallClock:
    """The wall clock behind the same interface as SimClock (the real-time simulated rig)."""

    def now(self) -> float:
        return time.monotonic()

    def wait_until(self, t: float, stop: threading.Event) -> bool:
        """True once t has come; False when stop was set first."""
        return not stop.wait(max(0.0, t - self.now()))


class SimClock:
    """Simulated seconds, moved on only by ``advance_to``; any thread may wait on it."""

    def __init__(self, start: float = 0.0):
        self._now = float(start)
        self._changed = threading.Condition()

    def now(self) -> float:
        with self._changed:
            return self._now

    def advance_to(self, t: float) -> None:
        with self._changed:
            if t < self._now:
                raise ValueError(f'simulated time runs forward: {t} < {self._now}')
            self._now = float(t)
            self._changed.notify_all()

    def wait_until(self, t: float, stop: threading.Event, poll_s: float = 0.1) -> bool:
        """True once simulated time reached t; False when stop was set first."""
        with self._changed:
            while self._now < t:
                if stop.is_set():
                    return False
                self._changed.wait(poll_s)
        return True


class ClockDriver:
    """Steps a SimClock (see the module docstring).

    motion_end() -> the end time of the arm's current move, or None when it is still;
    publish(t, moving) -> tell the graph the time is t (the node: the pose, then /clock);
    wait_frame(t) -> True once the graph has had the frame of time t, False on its timeout.
    """

    def __init__(
        self,
        clock: SimClock,
        speed: float,
        frame_period: float,
        motion_step: float,
        motion_end,
        publish,
        wait_frame,
        handoff_s: float = 0.02,
        wall=time.monotonic,
        sleep=time.sleep,
    ):
        if not speed > 0:
            raise ValueError(f'speed must be > 0 (or inf), got {speed}')
        if not (frame_period > 0 and motion_step >= frame_period):
            raise ValueError(
                f'need frame_period > 0 and motion_step >= frame_period, got '
                f'{frame_period}, {motion_step}'
            )
        self.clock, self.speed = clock, speed
        self.frame_period, self.motion_step = frame_period, motion_step
        self._motion_end, self._publish, self._wait_frame = motion_end, publish, wait_frame
        self._wall, self._sleep = wall, sleep
        self.handoff_s = handoff_s
        self._moved = False  # the last step ended a move
        self._anchor = None  # (wall, sim) the pace of a finite speed counts from
        self.steps = 0
        self.frames_late = 0  # steps whose frame did not come within wait_frame's timeout
        self.behind = 0  # steps after which a finite speed's pace was restarted

    def next_time(self) -> tuple[float, bool]:
        """(time of the next step, whether the arm moves during it)."""
        now = self.clock.now()
        end = self._motion_end()
        moving = end is not None and end > now
        if moving and math.isinf(self.speed):
            return min(now + self.motion_step, end), True
        return now + self.frame_period, moving

    def _await_next_move(self) -> None:
        """At max, after a move's end: a short wall wait for the next move to start."""
        deadline = self._wall() + self.handoff_s
        while self._wall() < deadline:
            end = self._motion_end()
            if end is not None and end > self.clock.now():
                return
            self._sleep(0.0005)

    def step(self) -> float:
        """One step: pace, advance, publish, wait for its frame. Returns the new time."""
        if self._moved and math.isinf(self.speed):
            self._await_next_move()
        t, moving = self.next_time()
        self._moved = moving
        if math.isfinite(self.speed):
            if self._anchor is None:
                self._anchor = (self._wall(), self.clock.now())
            due = self._anchor[0] + (t - self._anchor[1]) / self.speed
            delay = due - self._wall()
            if delay > 0:
                self._sleep(delay)
        self.clock.advance_to(t)
        self._publish(t, moving)
        self.steps += 1
        if not moving and not self._wait_frame(t):
            self.frames_late += 1
        if math.isfinite(self.speed) and self._wall() > due + self.frame_period / self.speed:
            # fell behind: the next step is due now, and the time lost is never caught up
            self._anchor = (self._wall() - self.frame_period / self.speed, t)
            self.behind += 1
        return t

    def run(self, stop: threading.Event) -> None:
        while not stop.is_set():
            self.step()


class FrameGate:
    """Which frame times the graph has had; ClockDriver.wait_frame for a node's callbacks."""

    def __init__(self, timeout_s: float, has_source=lambda: True):
        self.timeout_s = timeout_s
        self._has_source = has_source  # False: nobody produces frames, do not wait
        self._latest = -math.inf
        self._changed = threading.Condition()

    def had(self, t: float) -> None:
        """A frame of time t went through (called from a subscription)."""
        with self._changed:
            self._latest = max(self._latest, t)
            self._changed.notify_all()

    def wait(self, t: float) -> bool:
        """True once a frame at or after t (less 1 us of stamp rounding) went through."""
        if not self._has_source():
            return True
        with self._changed:
            return self._changed.wait_for(lambda: self._latest >= t - 1e-6, self.timeout_s)

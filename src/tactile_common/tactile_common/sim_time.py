"""The rig's time in a node: simulated time under ``use_sim_time``, the wall clock otherwise.

A simulated rig (``up.sh --sim --speed N``) publishes ``/clock`` and every node runs with
``use_sim_time``. rclpy's timers and ``get_clock()`` follow it; ``time.sleep``,
``time.monotonic`` deadlines and ``threading.Event.wait`` do not. The waits and deadlines
that measure the rig's time (a settle at depth, a tap's timeout) use these two helpers
instead; latency figures, TCP timeouts and reconnect backoff stay on the wall clock.
"""

from __future__ import annotations

import threading
import time

from rclpy.clock import ClockType, JumpThreshold
from rclpy.duration import Duration


def sim_time_active(clock) -> bool:
    """Whether ``clock`` (a node's ``get_clock()``) runs on simulated time now."""
    return clock.clock_type == ClockType.ROS_TIME and clock.ros_time_is_active


def rig_now(clock) -> float:
    """Seconds on the rig's clock: simulated time when active, else ``time.monotonic()``
    (so deadlines on a real rig do not jump with the system clock)."""
    if sim_time_active(clock):
        return clock.now().nanoseconds * 1e-9
    return time.monotonic()


def clock_wait(clock, seconds: float, cancel: threading.Event | None = None) -> bool:
    """Wait ``seconds`` of the rig's time; True when ``cancel`` was set first.

    On simulated time it wakes on each ``/clock`` step (a jump callback), so it ends at the
    first step at or past the deadline; otherwise it is ``cancel.wait`` (or ``time.sleep``).
    """
    cancel = cancel or threading.Event()
    if not sim_time_active(clock):
        return cancel.wait(max(0.0, seconds))
    end = clock.now().nanoseconds + int(max(0.0, seconds) * 1e9)
    woke = threading.Condition()

    def on_jump(_jump) -> None:
        with woke:
            woke.notify_all()

    threshold = JumpThreshold(
        min_forward=Duration(nanoseconds=1), min_backward=None, on_clock_change=True
    )
    with clock.create_jump_callback(threshold, post_callback=on_jump), woke:
        # the timeout only bounds how late a cancel is seen; time itself wakes the wait
        while clock.now().nanoseconds < end and sim_time_active(clock):
            if cancel.is_set():
                return True
            woke.wait(0.05)
    return cancel.is_set()

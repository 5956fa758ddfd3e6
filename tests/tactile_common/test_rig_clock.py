"""tactile_common.sim_time: the rig's clock in a node, simulated or wall."""

import threading
import time

from rclpy.clock import ROSClock
from rclpy.time import Time
from tactile_common.sim_time import clock_wait, rig_now, sim_time_active


def simulated_clock(seconds: float) -> ROSClock:
    """A ROS clock on simulated time at ``seconds``, as a node with use_sim_time after /clock."""
    clock = ROSClock()
    clock._set_ros_time_is_active(True)
    clock.set_ros_time_override(Time(seconds=seconds))
    return clock


def test_wall_clock_when_simulated_time_is_off():
    clock = ROSClock()
    assert not sim_time_active(clock)
    assert abs(rig_now(clock) - time.monotonic()) < 0.5
    cancel = threading.Event()
    assert clock_wait(clock, 0.01, cancel) is False
    cancel.set()
    assert clock_wait(clock, 60.0, cancel) is True  # a set cancel ends it at once


def test_simulated_wait_ends_when_simulated_time_has_passed():
    clock = simulated_clock(10.0)
    assert sim_time_active(clock) and rig_now(clock) == 10.0
    result = []
    waiter = threading.Thread(target=lambda: result.append(clock_wait(clock, 1.0)))
    waiter.start()
    clock.set_ros_time_override(Time(seconds=10.5))
    waiter.join(0.3)
    assert waiter.is_alive()  # wall time passes, simulated time has not
    clock.set_ros_time_override(Time(seconds=11.0))
    waiter.join(2.0)
    assert result == [False]


def test_simulated_wait_is_cancelled():
    clock = simulated_clock(0.5)
    cancel = threading.Event()
    result = []
    waiter = threading.Thread(target=lambda: result.append(clock_wait(clock, 5.0, cancel)))
    waiter.start()
    cancel.set()
    waiter.join(2.0)
    assert result == [True]

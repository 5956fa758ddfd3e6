"""Simulated time, ROS-free: the clock, how the driver steps it, and the arm's moves on it."""

import math
import threading

import numpy as np
import pytest
from abb_rapid_bridge.sim_clock import ClockDriver, FrameGate, SimClock, parse_speed
from abb_rapid_bridge.sim_core import KinematicArm, SimController
from abb_rapid_bridge.transforms import Frame

from abb_rapid_bridge import client as rc
from abb_rapid_bridge import protocol, transforms

WORKSPACE = (-0.3, 0.3, -0.2, 0.2, 0.003, 0.3)
START = Frame([0.0, 0.0, 0.030], transforms.IDENTITY)
PERIOD = 1 / 30


def test_parse_speed():
    assert parse_speed('') == 0.0 and parse_speed('off') == 0.0
    assert parse_speed('max') == math.inf and parse_speed(' MAX ') == math.inf
    assert parse_speed('2.5') == 2.5
    for bad in ('0', '-1', 'fast', 'nan', 'inf'):
        with pytest.raises(ValueError, match='sim speed'):
            parse_speed(bad)


def test_sim_clock_waits_until_advanced_and_never_runs_back():
    clock, stop = SimClock(), threading.Event()
    woke = []
    waiter = threading.Thread(target=lambda: woke.append(clock.wait_until(1.0, stop)))
    waiter.start()
    clock.advance_to(0.5)
    waiter.join(0.2)
    assert waiter.is_alive()  # half-way: still waiting
    clock.advance_to(1.0)
    waiter.join(2.0)
    assert woke == [True]
    with pytest.raises(ValueError, match='forward'):
        clock.advance_to(0.9)
    stop.set()
    assert clock.wait_until(5.0, stop) is False


class FakeWall:
    """A wall clock that only moves when slept on (and by what a frame costs)."""

    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t

    def sleep(self, seconds):
        self.t += seconds


def driver(speed, end=None, frame_cost=0.0, frame_had=True, motion_step=0.5, handoff_s=0.02):
    clock, wall = SimClock(), FakeWall()
    published = []

    def wait_frame(_t):
        wall.t += frame_cost
        return frame_had

    d = ClockDriver(
        clock,
        speed,
        PERIOD,
        motion_step,
        lambda: end,
        lambda t, moving: published.append((t, moving)),
        wait_frame,
        handoff_s=handoff_s,
        wall=wall,
        sleep=wall.sleep,
    )
    return d, clock, wall, published


def test_still_arm_steps_frame_by_frame_and_max_waits_only_on_frames():
    d, clock, wall, published = driver(math.inf, frame_cost=0.004)
    for _ in range(30):
        d.step()
    assert clock.now() == pytest.approx(1.0)
    assert [m for _, m in published] == [False] * 30
    np.testing.assert_allclose(np.diff([t for t, _ in published]), PERIOD)
    assert wall.t == pytest.approx(30 * 0.004)  # no pacing: as fast as the frames come


def test_max_speed_crosses_a_move_in_long_steps_landing_on_its_end():
    d, clock, wall, published = driver(math.inf, end=1.2, motion_step=0.5, frame_cost=0.01)
    times = [d.step() for _ in range(4)]
    assert times[:3] == pytest.approx([0.5, 1.0, 1.2])
    assert [m for _, m in published[:3]] == [True] * 3
    assert times[3] == pytest.approx(1.2 + PERIOD)  # still again: a frame period
    # moving steps wait for no frame; the still one does, after the handoff wait for a move
    assert wall.t == pytest.approx(0.02 + 0.01, abs=1e-3)


def test_max_speed_goes_from_move_to_move_with_no_time_between():
    ends = iter([1.0, 1.0, 1.0, 2.5])  # the next move is commanded during the handoff wait
    clock = SimClock()
    wall = FakeWall()
    d = ClockDriver(
        clock,
        math.inf,
        PERIOD,
        5.0,
        lambda: next(ends, 2.5),
        lambda t, m: None,
        lambda t: True,
        wall=wall,
        sleep=wall.sleep,
    )
    assert [d.step(), d.step()] == pytest.approx([1.0, 2.5])
    assert d.steps == 2 and wall.t < 0.02


def test_finite_speed_paces_to_n_times_the_wall_and_steps_every_frame_while_moving():
    # frames would cost 10 ms each, but no frame of a moving arm is waited on: a move takes
    # its simulated time / N of wall time however slow the graph
    d, clock, wall, published = driver(10.0, end=5.0, frame_cost=0.010)
    for _ in range(60):
        d.step()
    assert clock.now() == pytest.approx(2.0)
    assert wall.t == pytest.approx(0.2, rel=1e-6)
    assert all(moving for _, moving in published)
    assert d.behind == 0


def test_finite_speed_falls_behind_without_catching_up():
    # each frame costs 10 ms of wall time: 30 Hz at 10x would need 300 frames a second
    d, clock, wall, _ = driver(10.0, frame_cost=0.010)
    for _ in range(30):
        d.step()
    assert d.behind > 20
    assert wall.t == pytest.approx(30 * 0.010, rel=0.15)  # never slept to catch up
    assert clock.now() == pytest.approx(1.0)


def test_frames_that_do_not_come_are_counted_and_time_goes_on():
    d, clock, _, _ = driver(math.inf, frame_had=False)
    d.step()
    d.step()
    assert d.frames_late == 2 and clock.now() == pytest.approx(2 * PERIOD)


def test_frame_gate():
    gate = FrameGate(timeout_s=0.05)
    gate.had(1.0)
    assert gate.wait(1.0) and gate.wait(0.5)
    assert not gate.wait(1.1)  # times out
    assert FrameGate(0.05, has_source=lambda: False).wait(9.0)
    done = []
    waiter = threading.Thread(target=lambda: done.append(gate.wait(2.0)))
    waiter.start()
    gate.had(2.0)
    waiter.join(2.0)
    assert done == [True]


def test_a_move_takes_its_distance_over_speed_of_simulated_time():
    clock = SimClock()
    arm = KinematicArm(START, WORKSPACE, linear_speed=0.01, clock=clock.now)
    with SimController(arm, port=0, clock=clock) as server:
        client = rc.RapidClient('127.0.0.1', server.port, reply_timeout=5.0)
        client.connect()
        client.set_speed(10.0, 90.0)
        reply = []
        target = protocol.pose_to_wire([0.0, 0.0, 0.020], transforms.IDENTITY)  # 10 mm: 1 s
        mover = threading.Thread(target=lambda: reply.append(client.move_linear(target)))
        mover.start()
        deadline = threading.Event()
        while arm.motion_end() is None and not deadline.wait(0.01):
            pass
        assert arm.motion_end() == pytest.approx(1.0)
        clock.advance_to(0.5)
        mover.join(0.3)
        assert mover.is_alive()  # no reply before the move's end in simulated time
        np.testing.assert_allclose(arm.sensor_pose().position, [0, 0, 0.025], atol=1e-9)
        clock.advance_to(1.0)
        mover.join(5.0)
        assert not mover.is_alive() and len(reply) == 1
        np.testing.assert_allclose(arm.sensor_pose().position, [0, 0, 0.020], atol=1e-9)
        client.close()

"""decision_core in a fault: a retry waits while a dependency is missing, the attempt the fault
failed is not counted, and the node's bound gives the episode up with the reason."""

import math

import numpy as np
from sequential_decision.decision_core import EpisodeRunner, SendTap, Timeouts
from sequential_decision.policies import PolicySettings
from tactile_common.tap_targets import Pose2D, TargetLimits

LIMITS = TargetLimits((-0.33, 0.33, -0.1, 0.1), (-math.pi / 2, math.pi / 2), ((-0.03, 0.03),))
LOST = 'connection lost during the move to tap approach pose (timed out)'


class Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def runner(clock, missing, retries=1):
    return EpisodeRunner(
        1,
        Pose2D(0.004, 0.0, math.radians(20)),
        PolicySettings,
        LIMITS,
        Timeouts(
            tap_timeout_s=5.0, prediction_timeout_s=1.0, retry_delay_s=0.5, max_tap_retries=retries
        ),
        np.random.default_rng(1),
        clock=clock,
        unavailable=lambda: missing[0],
    )


def test_a_retry_waits_out_the_fault_and_its_attempt_is_not_counted():
    clock, missing = Clock(), ['']
    r = runner(clock, missing, retries=1)
    [first] = r.begin()
    missing[0] = 'robot: the bridge is not connected (for 0 s)'
    assert r.on_tap_result(False, 0, LOST) == []
    for _ in range(100):  # 50 s of faults: no retry goes out, nothing is given up
        clock.now += 0.5
        assert r.poll() == [] and r.state == 'waiting_retry' and not r.done
    missing[0] = ''
    [retry] = r.poll()
    assert isinstance(retry, SendTap) and retry.attempt == first.attempt == 0
    # The retries are the target's again: one failure without a fault is retried once...
    r.on_tap_result(False, 0, 'tap failed: the gel slipped')
    clock.now += 0.6
    [again] = r.poll()
    assert again.attempt == 1
    # ...and the next gives up, counting only the target's attempts.
    r.on_tap_result(False, 0, 'tap failed: the gel slipped')
    assert r.done and '2 attempt(s)' in r.outcome.reason


def test_a_fault_before_the_status_shows_it_still_waits_and_only_a_long_one_is_given_up():
    clock, missing = Clock(), ['']
    r = runner(clock, missing, retries=0)
    r.begin()
    # The bridge says the robot is not there before its next status does: with no retries
    # left, the episode still waits one delay for the status to show the fault.
    assert (
        r.on_tap_result(False, 0, 'refused: current pose unknown (not connected); not moving')
        == []
    )
    missing[0] = 'robot: the bridge is not connected (for 1 s)'
    clock.now += 0.6
    assert r.poll() == [] and not r.done
    # The node's bound: the episode in flight is given up once, with what was missing.
    assert r.abandon('waited 300 s (fault_wait_s) for: robot: ...') == []
    assert r.done and not r.outcome.accepted
    assert r.outcome.reason == 'gave up: waited 300 s (fault_wait_s) for: robot: ...'
    assert r.abandon('again') == [] and 'again' not in r.outcome.reason


def test_a_fault_that_passes_within_the_retry_delay_still_frees_its_attempt():
    clock, missing = Clock(), ['']
    r = runner(clock, missing, retries=0)
    r.begin()
    r.on_tap_result(False, 0, LOST)
    missing[0] = 'robot: the bridge is not connected (for 0 s)'
    clock.now += 0.1
    assert r.poll() == []  # seen before the delay is over
    missing[0] = ''
    clock.now += 0.5
    [retry] = r.poll()
    assert retry.attempt == 0 and not r.done

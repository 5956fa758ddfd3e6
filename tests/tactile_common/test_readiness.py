"""tactile_common.readiness: what is missing, why and since when; the bounded fault wait; what
the graph's status messages say."""

import pytest
from tactile_common.readiness import (
    FaultWait,
    Readiness,
    bridge_problem,
    predictor_problem,
    robot_unavailable,
    tracker_problem,
)


class Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def test_a_dependency_is_missing_while_it_says_so_and_once_it_falls_silent():
    clock = Clock()
    r = Readiness(clock)
    r.require('robot', silent_after_s=3.0, source='/bridge/status')
    r.require('tap_server')
    assert r.ready and r.summary() == ''  # never heard: not holding anything back
    r.report('robot', '')
    clock.now += 2.9
    assert r.ready
    clock.now += 0.2  # 3.1 s without a status: the node is gone
    [missing] = r.missing()
    assert missing.name == 'robot' and missing.since == 100.0
    assert 'silent' in missing.reason and '/bridge/status' in missing.reason
    r.report('robot', 'the bridge is not connected')
    clock.now += 4.0
    r.report('robot', 'the bridge is not connected')  # still down: the fault's start is kept
    r.report('tap_server', 'no Tap action server')
    assert [m.name for m in r.missing()] == ['robot', 'tap_server']
    assert r.missing()[0].since == pytest.approx(103.1)
    assert r.summary().startswith('robot: the bridge is not connected (for 4 s); tap_server')
    r.report('robot')
    r.report('tap_server')
    assert r.ready
    assert r.faults == 2  # robot, tap_server: each counted once, when it began


def test_silence_needs_a_positive_bound():
    with pytest.raises(ValueError):
        Readiness().require('x', silent_after_s=0.0)


def test_the_fault_wait_counts_from_each_fault_and_passes_its_limit():
    clock = Clock()
    wait = FaultWait(10.0, clock)
    assert wait.update(False) == 0.0 and not wait.exceeded
    assert wait.update(True) == 0.0 and wait.faults == 1
    clock.now += 6.0
    assert wait.update(True) == 6.0 and not wait.exceeded
    assert wait.update(False) == 0.0  # back: the next fault starts a new wait
    clock.now += 20.0
    wait.update(True)
    clock.now += 10.5
    assert wait.exceeded and wait.faults == 2
    for bad in (0.0, -1.0, float('inf'), float('nan')):
        with pytest.raises(ValueError):
            FaultWait(bad)


def test_status_checks_read_the_nodes_own_key_values():
    assert bridge_problem({'connected': 'True'}) == ''
    assert 'not connected' in bridge_problem({'connected': 'False'}, 'not connected: refused')
    assert bridge_problem({}) == ''  # an older bridge without the key
    assert tracker_problem({'fps': '29.8'}) == ''
    assert 'no camera frames' in tracker_problem({'fps': '0.0'})
    assert tracker_problem({'fps': 'garbage'}) == ''
    assert predictor_problem({'models_loaded': 'true'}) == ''
    assert 'no model' in predictor_problem({'models_loaded': 'false'}, 'no models in /m')


def test_failed_taps_that_mean_the_robot_was_not_there():
    assert robot_unavailable('refused: current pose unknown (not connected, ...); not moving')
    assert robot_unavailable('connection lost during the move to tap depth pose (timeout)')
    assert robot_unavailable('no Tap action server on robot/tap')
    assert not robot_unavailable('refused: tap depth 8.00 mm outside [0, 5.00] mm')
    assert not robot_unavailable('goal rejected by the bridge (busy or not ready)')

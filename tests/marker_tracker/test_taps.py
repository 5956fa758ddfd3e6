"""Tap aggregation: N frames after AT_DEPTH into one observation, or a reported failure."""

import numpy as np
import pytest
from marker_tracker.taps import (
    TapAggregator,
    TapFailure,
    TapObservationData,
)
from tactile_common.tap_phase import AT_DEPTH, DONE, FAILED, STARTED

TRACKED = np.ones(4, bool)


def frame(value):
    return np.full(8, float(value))


def test_averages_the_n_frames_after_at_depth():
    taps = TapAggregator(n_frames=5, timeout_s=1.0)
    assert taps.on_frame(frame(100), TRACKED, stamp=5, now=0.0) is None  # no tap pending
    assert taps.on_event(7, STARTED, stamp=8, now=0.0) is None
    assert taps.on_event(7, AT_DEPTH, stamp=10, now=0.0) is None
    assert taps.on_frame(frame(100), TRACKED, stamp=9, now=0.01) is None  # captured before depth
    outputs = [taps.on_frame(frame(v), TRACKED, stamp=10 + v, now=0.02 * v) for v in range(1, 6)]
    assert outputs[:4] == [None] * 4
    observation = outputs[4]
    assert isinstance(observation, TapObservationData)
    assert observation.tap_id == 7 and observation.frames_averaged == 5 and observation.stamp == 15
    np.testing.assert_allclose(observation.displacement, frame(3.0))
    assert observation.displacement.dtype == np.float32
    assert taps.pending_tap is None
    assert taps.on_frame(frame(1), TRACKED, stamp=20, now=0.2) is None  # one observation per tap


def test_n_tracked_counts_markers_tracked_in_every_frame():
    taps = TapAggregator(n_frames=2, timeout_s=1.0, min_tracked=2)
    taps.on_event(1, AT_DEPTH, 0, 0.0)
    taps.on_frame(frame(0), np.array([True, False, True, True]), 1, 0.0)
    observation = taps.on_frame(frame(0), np.array([True, True, False, True]), 2, 0.0)
    assert observation.n_tracked == 2


def test_frames_with_too_few_tracked_markers_are_skipped():
    taps = TapAggregator(n_frames=1, timeout_s=1.0, min_tracked=3)
    taps.on_event(1, AT_DEPTH, 0, 0.0)
    assert taps.on_frame(frame(9), np.array([True, False, False, True]), 1, 0.0) is None
    assert taps.on_frame(frame(2), TRACKED, 2, 0.0).displacement[0] == 2


def test_timeout_emits_nothing_and_reports():
    taps = TapAggregator(n_frames=5, timeout_s=0.5)
    taps.on_event(3, AT_DEPTH, 0, now=10.0)
    taps.on_frame(frame(1), TRACKED, 1, now=10.1)
    assert taps.check_timeout(now=10.4) is None
    failure = taps.check_timeout(now=10.6)
    assert (
        isinstance(failure, TapFailure)
        and failure.reason == 'timeout'
        and failure.frames_collected == 1
    )
    assert taps.pending_tap is None
    assert taps.on_frame(frame(1), TRACKED, 2, now=10.7) is None


def test_a_late_frame_after_the_deadline_reports_timeout_not_an_average():
    taps = TapAggregator(n_frames=2, timeout_s=0.5)
    taps.on_event(3, AT_DEPTH, 0, now=0.0)
    taps.on_frame(frame(1), TRACKED, 1, now=0.1)
    outcome = taps.on_frame(frame(1), TRACKED, 2, now=0.9)
    assert isinstance(outcome, TapFailure) and outcome.reason == 'timeout'


def test_frames_past_the_dwell_window_end_the_tap_without_an_average():
    taps = TapAggregator(n_frames=5, timeout_s=10.0, window_s=0.25)
    taps.on_event(8, AT_DEPTH, stamp=100.0, now=0.0)
    for k in range(3):  # 30 fps: three frames inside the dwell
        assert taps.on_frame(frame(1), TRACKED, stamp=100.0 + 0.033 * (k + 1), now=0.1) is None
    outcome = taps.on_frame(frame(1), TRACKED, stamp=100.3, now=0.2)  # the robot is retracting
    assert (
        isinstance(outcome, TapFailure)
        and outcome.reason == 'window'
        and outcome.frames_collected == 3
    )
    assert taps.pending_tap is None


@pytest.mark.parametrize('phase', [DONE, FAILED])
def test_tap_ending_early_reports_and_clears(phase):
    taps = TapAggregator(n_frames=5, timeout_s=1.0)
    taps.on_event(4, AT_DEPTH, 0, 0.0)
    assert taps.on_event(99, phase, 0, 0.0) is None  # another tap's event changes nothing
    failure = taps.on_event(4, phase, 0, 0.0)
    assert failure.reason == 'ended' and failure.tap_id == 4 and taps.pending_tap is None


def test_new_tap_supersedes_an_unfinished_one():
    taps = TapAggregator(n_frames=5, timeout_s=1.0)
    taps.on_event(1, AT_DEPTH, 0, 0.0)
    failure = taps.on_event(2, AT_DEPTH, 1, 0.0)
    assert failure.tap_id == 1 and failure.reason == 'superseded' and taps.pending_tap == 2


def test_cancel():
    taps = TapAggregator()
    assert taps.cancel() is None
    taps.on_event(5, AT_DEPTH, 0, 0.0)
    assert taps.cancel().tap_id == 5


@pytest.mark.parametrize('kwargs', [dict(n_frames=0), dict(timeout_s=0.0), dict(window_s=-1.0)])
def test_invalid_settings(kwargs):
    with pytest.raises(ValueError):
        TapAggregator(**kwargs)


def test_each_marker_is_averaged_over_the_frames_that_tracked_it():
    taps = TapAggregator(n_frames=3, timeout_s=1.0)
    taps.on_event(1, AT_DEPTH, 0, 0.0)
    # marker 1 is tracked in frames 1 and 3 only; marker 3 in none (its values are filled)
    tracked = [
        np.array([True, True, True, False]),
        np.array([True, False, True, False]),
        np.array([True, True, True, False]),
    ]
    values = [
        np.array([1, 1, 2, 2, 3, 3, 7, 7.0]),
        np.array([1, 1, 9, 9, 3, 3, 8, 8.0]),
        np.array([4, 4, 4, 4, 3, 3, 9, 9.0]),
    ]
    for stamp, (value, mask) in enumerate(zip(values, tracked, strict=True), start=1):
        observation = taps.on_frame(value, mask, stamp, 0.0)
    np.testing.assert_allclose(observation.displacement, [2, 2, 3, 3, 3, 3, 8, 8])
    assert observation.n_tracked == 2 and observation.n_filled == 1
    assert observation.filled.tolist() == [False, False, False, True]


def test_frames_with_no_marker_tracked_never_count():
    taps = TapAggregator(n_frames=1, timeout_s=1.0, min_tracked=0)
    taps.on_event(1, AT_DEPTH, 0, 0.0)
    assert taps.on_frame(frame(9), np.zeros(4, bool), 1, 0.0) is None
    assert taps.on_frame(frame(2), TRACKED, 2, 0.0).n_filled == 0

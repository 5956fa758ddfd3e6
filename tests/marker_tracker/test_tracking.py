"""Tracking: one-to-one gated assignment, reference building, lost markers, re-acquisition."""

import numpy as np
import pytest
from marker_tracker.ordering import nearest_neighbour_distances
from marker_tracker.tracking import MarkerTracker, assign
from tactile_common.lost_markers import fill_lost, neighbour_table


def test_assign_is_one_to_one_and_gated():
    predicted = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0]])
    detections = np.array([[10.4, 0.0], [0.2, 0.0], [0.5, 0.0], [50.0, 0.0]])
    rows, cols = assign(predicted, detections, gate=3.0)
    pairs = dict(zip(rows.tolist(), cols.tolist(), strict=True))
    assert pairs == {0: 1, 1: 0}  # marker 2 has nothing within the gate; detection 3 is nobody's
    assert len(set(cols.tolist())) == len(cols)


def test_assign_prefers_more_pairs_over_a_shorter_total():
    predicted = np.array([[0.0, 0.0], [4.0, 0.0]])
    detections = np.array([[2.0, 0.0], [6.5, 0.0]])
    # Greedy nearest would give marker 1 -> detection 0 and lose marker 0; two gated pairs exist.
    rows, cols = assign(predicted, detections, gate=3.0)
    assert dict(zip(rows.tolist(), cols.tolist(), strict=True)) == {0: 0, 1: 1}


def test_assign_handles_empty_inputs():
    assert assign(np.zeros((0, 2)), np.zeros((3, 2)), 1.0)[0].size == 0
    assert assign(np.zeros((3, 2)), np.zeros((0, 2)), 1.0)[0].size == 0


def tracker_with_reference(lattice, frames=3, seed=0):
    rng = np.random.default_rng(seed)
    tracker = MarkerTracker(len(lattice), reference_frames=frames)
    states = [
        tracker.update(rng.permutation(lattice + rng.normal(0, 0.1, lattice.shape))).state
        for _ in range(frames)
    ]
    assert states == ['building'] * (frames - 1) + ['tracking']
    return tracker


def test_waits_until_enough_markers_are_seen(lattice):
    tracker = MarkerTracker(127)
    result = tracker.update(lattice[:100])
    assert result.state == 'waiting' and 'found 100 of 127' in result.message
    assert result.displacement is None


def test_reference_is_the_mean_of_the_reference_frames_in_canonical_order(lattice):
    tracker = tracker_with_reference(lattice, frames=5)
    np.testing.assert_allclose(tracker.reference, lattice, atol=0.3)  # mean of 5 frames, noise 0.1
    assert tracker.spacing == pytest.approx(
        np.median(nearest_neighbour_distances(lattice)), rel=0.02
    )


def test_identities_survive_a_press_with_large_motion(lattice):
    tracker = tracker_with_reference(lattice)
    rng = np.random.default_rng(1)
    centre = lattice[40]
    for depth in list(np.linspace(0, 1, 8)) + list(np.linspace(1, 0, 8)):
        offset = lattice - centre
        push = 12.0 * depth * np.exp(-(np.hypot(*offset.T) ** 2) / (2 * 60.0**2))
        truth = lattice + push[:, None] * offset / np.maximum(np.hypot(*offset.T), 1)[:, None]
        result = tracker.update(rng.permutation(truth + rng.normal(0, 0.2, truth.shape)))
        assert result.n_tracked == 127
        np.testing.assert_allclose(result.positions, truth, atol=1.0)
        np.testing.assert_allclose(
            result.displacement, (truth - tracker.reference).ravel(), atol=1.0
        )


def test_lost_markers_are_filled_from_their_neighbours_flagged_and_reacquired(lattice):
    tracker = tracker_with_reference(lattice)
    hidden = np.array([3, 10, 50, 51, 52, 60, 61, 90, 100, 126])
    shift = np.array([2.0, -1.0])
    tracker.update(lattice + shift)
    visible = np.setdiff1d(np.arange(127), hidden)
    for step in range(4):  # markers move on while hidden
        moved = lattice + shift * (step + 2)
        result = tracker.update(moved[visible])
        assert not result.tracked[hidden].any() and result.tracked[visible].all()
        assert result.filled.tolist() == (~result.tracked).tolist() and result.n_filled == 10
        # the one rule (tactile_common.lost_markers) from the tracked markers' displacement
        measured = np.where(result.tracked[:, None], moved - tracker.reference, np.nan)
        expected = fill_lost(measured, tracker.reference)
        np.testing.assert_allclose(result.displacement, expected.ravel(), atol=1e-9)
        np.testing.assert_allclose(result.positions[hidden], moved[hidden], atol=0.3)
        np.testing.assert_allclose(result.positions[visible], moved[visible])
    moved = lattice + shift * 6  # reappear 12 px from where they were last seen
    result = tracker.update(moved)
    assert result.tracked.all() and not result.filled.any()
    np.testing.assert_allclose(result.positions, moved)


def test_a_frame_with_no_marker_matched_fills_nothing(lattice):
    tracker = tracker_with_reference(lattice)
    before = tracker.update(lattice + 1.0)
    result = tracker.update(np.empty((0, 2)))
    assert result.n_tracked == 0 and result.n_filled == 0
    np.testing.assert_allclose(result.positions, before.positions)


def test_the_lattice_shares_the_tactile_common_rule_and_neighbour_table(lattice):
    from marker_tracker import images_to_dataset, tracking
    from tactile_common import lost_markers

    tracker = tracker_with_reference(lattice)
    np.testing.assert_array_equal(tracker.lattice.neighbours, neighbour_table(tracker.reference))
    # one function, imported, not a copy: the tracker, and images_to_dataset through its lattice
    assert tracking.fill_lost is lost_markers.fill_lost
    assert tracking.neighbour_mean is lost_markers.neighbour_mean
    assert images_to_dataset.FillError is lost_markers.FillError


def test_a_spurious_detection_far_from_any_marker_is_not_matched(lattice):
    tracker = tracker_with_reference(lattice)
    result = tracker.update(
        np.vstack([lattice[1:], [[lattice[0, 0] + 25.0, lattice[0, 1] + 15.0]]])
    )
    assert not result.tracked[0] and result.n_tracked == 126


def test_reset_forgets_the_reference(lattice):
    tracker = tracker_with_reference(lattice)
    tracker.reset()
    assert not tracker.reference_ready
    assert tracker.update(lattice + 5.0).state == 'building'


@pytest.mark.parametrize(
    'kwargs', [dict(n_markers=1), dict(reference_frames=0), dict(max_jump=0.0)]
)
def test_invalid_tracker_settings(kwargs):
    with pytest.raises(ValueError):
        MarkerTracker(**kwargs)


def test_a_single_reference_frame_fixes_the_reference_at_once(lattice):
    tracker = MarkerTracker(127, reference_frames=1)
    result = tracker.update(lattice)
    assert result.state == 'tracking' and tracker.reference_ready
    np.testing.assert_allclose(result.displacement, 0.0)


@pytest.mark.parametrize(
    'shape,amplitude,width', [('dome', 0.8, 50.0), ('dome', 1.0, 50.0), ('ring', 0.8, 30.0)]
)
def test_a_press_beyond_the_gate_in_one_frame_never_swaps_identities(
    lattice, shape, amplitude, width
):
    """Markers move up to a full spacing in one frame (the gate is half a spacing): the later
    passes follow the press from its edge inwards and the consistency check refuses the
    neighbour-stealing matches that plain gated assignment makes here."""
    tracker = tracker_with_reference(lattice)
    offset = lattice - lattice[0]
    distance = np.hypot(*offset.T)
    centre = 0.0 if shape == 'dome' else 40.0
    push = amplitude * tracker.spacing * np.exp(-((distance - centre) ** 2) / (2 * width**2))
    pressed = lattice + push[:, None] * offset / np.maximum(distance, 1.0)[:, None]
    result = tracker.update(pressed)
    assert result.n_tracked == 127
    np.testing.assert_allclose(result.positions, pressed)


def test_frames_of_random_noise_never_become_the_reference():
    """Five noise frames used to become the reference (0 of 127 tracked after); now the tracker
    keeps waiting and says why."""
    from marker_tracker.detection import MarkerDetector

    rng = np.random.default_rng(0)
    detector, tracker = MarkerDetector(), MarkerTracker(127, reference_frames=5)
    results = []
    for _ in range(10):
        frame = rng.integers(0, 256, (480, 640), dtype=np.uint8)
        results.append(tracker.update(detector.detect(frame)))
    assert max(r.n_detected for r in results) >= 127  # enough blobs to have fooled it before
    assert all(r.state == 'waiting' for r in results)
    assert not tracker.reference_ready
    refused = [r.message for r in results if 'lattice' in r.message]
    assert refused and 'do not form the 127-marker lattice' in refused[0]
    assert tracker.reference_rejections['not_a_lattice'] == len(refused)


def test_a_lattice_that_moves_during_the_reference_frames_is_refused(lattice):
    tracker = MarkerTracker(127, reference_frames=3)
    assert tracker.update(lattice).state == 'building'
    moved = tracker.update(lattice + [9.0, 0.0])  # 0.3 spacings: the tip touched or moved
    assert moved.state == 'waiting' and 'moved more than 0.25 spacings' in moved.message
    assert tracker.reference_rejections == {'moved': 1}
    for _ in range(3):
        result = tracker.update(lattice + [9.0, 0.0])
    assert result.state == 'tracking'  # still again: accepted


def test_a_reference_frame_with_markers_missing_is_refused(lattice):
    tracker = MarkerTracker(127, reference_frames=2)
    tracker.update(lattice)
    result = tracker.update(lattice[:120])
    assert result.state == 'waiting' and 'matched only 120 of 127' in result.message


def test_a_lattice_with_a_ring_gap_is_not_a_reference(lattice):
    tracker = MarkerTracker(120, reference_frames=1)
    holes = np.delete(lattice, [8, 9, 10, 11, 12, 13, 14], axis=0)  # seven pins of ring 2
    result = tracker.update(holes)
    assert result.state == 'waiting' and 'ring 2 has' in result.message

"""Single-frame correspondence: whole-skin shift and rotation plus a press, lost never invented."""

import numpy as np
import pytest
from marker_tracker.correspondence import ReferenceMatcher, rotation_matrix
from marker_tracker.ordering import nearest_neighbour_distances
from marker_tracker.tracking import MarkerTracker, assign


def moved(lattice, shift_spacings, angle_deg, press_px=0.0, seed=0):
    """The lattice pressed near one side, rotated about its centre and shifted, in random order."""
    rng = np.random.default_rng(seed)
    spacing = np.median(nearest_neighbour_distances(lattice))
    centre = lattice[0]
    contact = lattice[40]
    offset = lattice - contact
    distance = np.maximum(np.hypot(*offset.T), 1.0)
    push = press_px * np.exp(-(distance**2) / (2 * 45.0**2))
    pressed = lattice + push[:, None] * offset / distance[:, None]
    direction = rng.uniform(0, 2 * np.pi)
    shift = shift_spacings * spacing * np.array([np.cos(direction), np.sin(direction)])
    truth = centre + (pressed - centre) @ rotation_matrix(np.deg2rad(angle_deg)).T + shift
    truth += rng.normal(0, 0.2, truth.shape)
    order = rng.permutation(len(truth))
    return truth, truth[order], order


def correct_and_wrong(found, order):
    """Pairs whose detection is the marker's own, and pairs that are not."""
    right = order[found.cols] == found.rows
    return int(right.sum()), int((~right).sum())


@pytest.mark.parametrize(
    'shift,angle,press,seed',
    [(1.5, 10.0, 0.0, 0), (1.4, -9.0, 14.0, 1), (0.7, 4.0, 16.0, 2), (1.2, -10.0, 10.0, 3)],
)
def test_shift_rotation_and_press_are_matched_without_a_wrong_pair(
    lattice, shift, angle, press, seed
):
    truth, detections, order = moved(lattice, shift, angle, press, seed)
    found = ReferenceMatcher(lattice).match(detections)
    assert found.message == ''
    assert correct_and_wrong(found, order) == (127, 0)
    np.testing.assert_allclose(found.positions(detections), truth)
    assert found.rotation_deg == pytest.approx(angle, abs=1.5)


def test_plain_gated_matching_fails_on_the_same_frame(lattice):
    """The baseline the correspondence replaces: it pairs markers with neighbours' detections."""
    _, detections, order = moved(lattice, 1.4, -9.0, 14.0, seed=1)
    spacing = np.median(nearest_neighbour_distances(lattice))
    rows, cols = assign(lattice, detections, 0.5 * spacing)
    assert (order[cols] != rows).sum() > 20


def test_lost_markers_are_marked_and_never_invented(lattice):
    truth, detections, order = moved(lattice, 1.2, 6.0, 8.0, seed=4)
    hidden = np.array([0, 5, 17, 40, 41, 90, 126])
    keep = ~np.isin(order, hidden)
    spurious = np.array([[5.0, 5.0], [630.0, 470.0]])  # far from every marker
    frame = np.vstack([detections[keep], spurious])
    found = ReferenceMatcher(lattice).match(frame)
    kept_order = order[keep]
    assert set(found.rows.tolist()) == set(range(127)) - set(hidden.tolist())
    assert (kept_order[found.cols] == found.rows).all()  # spurious detections unmatched
    positions = found.positions(frame)
    assert np.isnan(positions[hidden]).all()
    np.testing.assert_allclose(positions[found.matched], truth[found.matched])
    # Their estimates follow the skin's motion, but they are flagged, not matched.
    assert not found.matched[hidden].any()
    assert np.hypot(*(found.predicted[hidden] - truth[hidden]).T).max() < 10.0


def test_random_points_are_refused_or_matched_sparsely(lattice):
    rng = np.random.default_rng(5)
    frame = rng.uniform([100, 40], [540, 440], (127, 2))
    found = ReferenceMatcher(lattice).match(frame)
    assert found.message or len(found.rows) < 127


def test_rotation_beyond_the_limit_is_refused(lattice):
    _, detections, _ = moved(lattice, 0.0, 20.0)
    found = ReferenceMatcher(lattice, max_rotation_deg=10.0).match(detections)
    assert 'rotated' in found.message and len(found.rows) == 0


@pytest.mark.parametrize(
    'kwargs', [dict(max_shift=0.0), dict(max_rotation_deg=40.0), dict(gate=0.0)]
)
def test_invalid_matcher_settings(lattice, kwargs):
    with pytest.raises(ValueError):
        ReferenceMatcher(lattice, **kwargs)


def test_tracker_relocates_a_frame_after_a_gap(lattice):
    tracker = MarkerTracker(127, reference_frames=1)
    tracker.update(lattice)
    truth, detections, order = moved(lattice, 1.3, 8.0, 10.0, seed=6)
    relocated = tracker.relocate(detections, ReferenceMatcher(tracker.lattice))
    assert relocated.n_tracked == 127
    np.testing.assert_allclose(relocated.positions, truth)
    tracked_on = MarkerTracker(127, reference_frames=1)
    tracked_on.update(lattice)
    plain = tracked_on.update(detections)  # frame-to-frame: the gate cannot bridge the jump
    assert plain.n_tracked < 127 or not np.allclose(plain.positions, truth)

"""Property: any image, however odd, gives a well-formed result and never an exception."""

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from marker_tracker.detection import MarkerDetector
from marker_tracker.synthetic import hex_lattice, render
from marker_tracker.tracking import MarkerTracker

N_MARKERS = 19
LATTICE = hex_lattice(N_MARKERS, 14.0) + (48.0, 40.0)
REFERENCE = render(LATTICE, shape=(80, 96), radius=3.0, noise_sigma=0.0)

images = st.one_of(
    arrays(np.uint8, st.tuples(st.integers(3, 96), st.integers(3, 120))),
    st.builds(
        lambda fill, shape: np.full(shape, fill, np.uint8),
        st.integers(0, 255),
        st.tuples(st.integers(3, 80), st.integers(3, 96)),
    ),
    st.builds(
        lambda seed: render(
            LATTICE + np.random.default_rng(seed).normal(0, 4, LATTICE.shape),
            shape=(80, 96),
            radius=3.0,
            rng=np.random.default_rng(seed),
        ),
        st.integers(0, 2**32 - 1),
    ),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(images, min_size=1, max_size=6))
def test_random_images_never_crash_the_tracker(frames):
    detector = MarkerDetector()
    tracker = MarkerTracker(N_MARKERS, reference_frames=1)
    tracker.update(detector.detect(REFERENCE))
    assert tracker.reference_ready
    for image in frames:
        detections = detector.detect(image)
        assert detections.ndim == 2 and detections.shape[1] == 2 and np.isfinite(detections).all()
        result = tracker.update(detections)
        assert result.state == 'tracking'
        assert result.positions.shape == (N_MARKERS, 2) and np.isfinite(result.positions).all()
        assert result.displacement.shape == (2 * N_MARKERS,)
        assert 0 <= result.n_tracked <= N_MARKERS


@settings(max_examples=100, deadline=None)
@given(arrays(np.uint8, st.tuples(st.integers(3, 64), st.integers(3, 64))))
def test_random_images_from_scratch_never_crash(image):
    tracker = MarkerTracker(N_MARKERS, reference_frames=2)
    for _ in range(3):
        result = tracker.update(MarkerDetector().detect(image))
        assert result.state in ('waiting', 'building', 'tracking')


points = st.one_of(
    arrays(
        np.float64,
        st.tuples(st.integers(0, 60), st.just(2)),
        elements=st.one_of(st.floats(-50, 200), st.just(np.nan)),
    ),
    st.builds(
        lambda seed, n: LATTICE[:n] + np.random.default_rng(seed).normal(0, 6, (n, 2)),
        st.integers(0, 2**32 - 1),
        st.integers(0, N_MARKERS),
    ),
)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(points)
def test_any_detections_give_a_one_to_one_correspondence(detections):
    from marker_tracker.correspondence import ReferenceMatcher

    found = ReferenceMatcher(LATTICE).match(detections)
    assert len(set(found.rows.tolist())) == len(found.rows) == len(found.cols)
    assert len(set(found.cols.tolist())) == len(found.cols)
    assert found.predicted.shape == LATTICE.shape
    positions = found.positions(detections)
    assert np.isnan(positions[~found.matched]).all()
    np.testing.assert_array_equal(positions[found.rows], detections[found.cols])

"""Canonical order: centre, then hex rings counter-clockwise on screen from the +x corner, any
input order."""

import numpy as np
import pytest
from marker_tracker.ordering import OrderingError, canonical_order, ring_indices
from marker_tracker.synthetic import dome_positions, hex_lattice


def test_hex_lattice_rings_have_6k_markers():
    points = hex_lattice(127, 10.0)
    hops = ring_indices(points, 0)
    assert [int((hops == k).sum()) for k in range(7)] == [1, 6, 12, 18, 24, 30, 36]


@pytest.mark.parametrize(
    'n_markers,rotation', [(127, 0.0), (127, 12.0), (127, -25.0), (331, 5.0), (37, 0.0)]
)
def test_order_is_recovered_from_shuffled_noisy_detections(n_markers, rotation):
    truth = dome_positions(
        n_markers,
        (300.0, 250.0),
        spacing=18.0 if n_markers > 200 else 28.0,
        dome_radius=240.0,
        rotation_deg=rotation,
    )
    rng = np.random.default_rng(n_markers)
    for _ in range(5):
        perm = rng.permutation(n_markers)
        observed = truth[perm] + rng.normal(0, 0.5, truth.shape)
        order = canonical_order(observed, n_markers)
        np.testing.assert_array_equal(perm[order], np.arange(n_markers))


def test_start_angle_picks_the_first_ring_direction():
    truth = hex_lattice(19, 20.0) + 100.0
    order = canonical_order(truth, 19, start_angle_deg=60.0)
    assert (
        order[0] == 0 and order[1] == 2
    )  # ring 1 starts at the 60 deg corner, then counter-clockwise


def test_extra_detections_outside_the_lattice_are_left_out():
    truth = dome_positions(127, (320.0, 240.0), spacing=28.0, dome_radius=220.0)
    spurious = np.array([[320.0, 20.0], [560.0, 240.0], [100.0, 400.0]])
    observed = np.vstack([spurious, truth])
    order = canonical_order(observed, 127)
    np.testing.assert_array_equal(order, np.arange(3, 130))


def test_too_few_detections_raise():
    with pytest.raises(OrderingError, match='found 100 markers'):
        canonical_order(hex_lattice(100, 10.0), 127)

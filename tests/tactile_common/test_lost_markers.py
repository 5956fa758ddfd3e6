"""The one lost-marker rule: a lost marker's displacement is its reference neighbours' mean."""

import numpy as np
import pytest
from tactile_common.lost_markers import FillError, fill_lost, neighbour_mean, neighbour_table


def hex_lattice(rings=6, spacing=30.0):
    """The 3K(K+1)+1 pins of a hexagonal lattice (127 for K = 6), centre first."""
    points = [
        (q + r / 2.0, r * np.sqrt(3) / 2.0)
        for q in range(-rings, rings + 1)
        for r in range(-rings, rings + 1)
        if abs(q + r) <= rings
    ]
    points = np.array(points) * spacing
    return points[np.argsort(np.hypot(*points.T), kind='stable')] + [320.0, 240.0]


REFERENCE = hex_lattice()
NEIGHBOURS = neighbour_table(REFERENCE)
RIM = np.flatnonzero(np.hypot(*(REFERENCE - REFERENCE[0]).T) > 5.5 * 30.0)


def field(points):
    """A smooth press-like displacement field (px): a radial bump over about three spacings
    plus a shear."""
    offset = points - REFERENCE[0]
    bump = 6.0 * np.exp(-(np.hypot(*offset.T) ** 2) / (2 * 100.0**2))
    return bump[:, None] * offset / 100.0 + offset @ np.array([[0.02, 0.01], [-0.01, 0.03]])


def test_the_neighbour_table_is_the_six_nearest_pins():
    assert REFERENCE.shape == (127, 2) and NEIGHBOURS.shape == (127, 6)
    distance = np.hypot(*(REFERENCE[NEIGHBOURS[0]] - REFERENCE[0]).T)
    np.testing.assert_allclose(distance, 30.0)  # the centre pin's hexagon
    assert 0 not in NEIGHBOURS[0]


def test_an_interior_lost_pin_of_a_linear_field_is_reconstructed_exactly():
    linear = (REFERENCE - 320.0) @ np.array([[0.05, -0.02], [0.03, 0.04]]) + [1.5, -2.0]
    lost = np.zeros(127, bool)
    lost[[0, 10, 40]] = True  # interior pins, their hexagons measured
    filled = fill_lost(np.where(lost[:, None], np.nan, linear).ravel(), REFERENCE, lost)
    assert filled.shape == (254,)
    np.testing.assert_allclose(filled.reshape(-1, 2), linear, atol=1e-9)


def test_an_interior_lost_pin_of_a_smooth_field_is_near_exact():
    truth = field(REFERENCE)
    lost = np.zeros(127, bool)
    lost[[5, 22, 61]] = True
    filled = fill_lost(truth, REFERENCE, lost)
    error = np.hypot(*(filled - truth)[lost].T)
    # within a tenth of the 2-6 px the field moves them (the mean misses the curvature term)
    assert (error < 0.1 * np.hypot(*truth[lost].T)).all()
    np.testing.assert_array_equal(filled[~lost], truth[~lost])  # measured values untouched


def test_rim_pins_are_filled_exactly_for_a_linear_field_and_closely_for_a_press():
    linear = (REFERENCE - 320.0) @ np.array([[0.05, -0.02], [0.03, 0.04]]) + [1.5, -2.0]
    lost = np.zeros(127, bool)
    lost[RIM[::3]] = True
    filled = fill_lost(linear, REFERENCE, lost)
    np.testing.assert_allclose(filled, linear, atol=1e-9)  # the plane, not the inner mean
    truth = field(REFERENCE)
    filled = fill_lost(truth, REFERENCE, lost)
    error = np.hypot(*(filled - truth)[lost].T)
    inner_mean = truth[NEIGHBOURS[lost]].mean(axis=1)  # what a plain neighbour mean gives
    assert error.mean() < 0.5 * np.hypot(*(inner_mean - truth[lost]).T).mean()


def test_a_rim_pin_with_neighbours_on_one_line_takes_their_mean():
    corner = int(np.argmax(REFERENCE[:, 0]))  # a corner of the hexagon: 3 neighbours
    lost = np.ones(127, bool)
    lost[NEIGHBOURS[corner][:2]] = False  # two measured neighbours: no plane
    values = np.zeros((127, 2))
    values[NEIGHBOURS[corner][:2]] = [[1.0, 2.0], [3.0, 4.0]]
    filled = fill_lost(values, REFERENCE, lost)
    np.testing.assert_allclose(filled[corner], [2.0, 3.0])
    assert np.isfinite(filled).all()  # every other pin reached in later passes


def test_a_lost_hexagon_is_filled_from_the_ring_around_it():
    truth = field(REFERENCE)
    lost = np.zeros(127, bool)
    lost[[0, *NEIGHBOURS[0]]] = True  # the centre pin and its whole hexagon
    displacement = np.where(lost[:, None], np.nan, truth)
    filled = fill_lost(displacement, REFERENCE)  # lost = the NaN rows
    assert np.isfinite(filled).all()
    ring, _ = neighbour_mean(displacement, ~lost, NEIGHBOURS, NEIGHBOURS[0])
    assert len(ring) == 6  # each pin of the hexagon has measured outer neighbours
    # The plane through the measured second ring spans the hole; a uniform shift of the skin and
    # a linear field are filled exactly, a press to within a fifth of how far it moved them.
    error = np.hypot(*(filled - truth)[lost].T)
    assert (error[1:] <= 0.2 * np.hypot(*truth[lost][1:].T)).all() and error[0] < 0.2
    linear = (REFERENCE - 320.0) @ np.array([[0.05, -0.02], [0.03, 0.04]]) + [1.5, -2.0]
    np.testing.assert_allclose(fill_lost(linear, REFERENCE, lost), linear, atol=1e-9)


def test_nothing_lost_returns_a_copy():
    truth = field(REFERENCE)
    filled = fill_lost(truth, REFERENCE, np.zeros(127, bool))
    np.testing.assert_array_equal(filled, truth)
    assert filled is not truth


def test_all_lost_is_refused_with_the_reason():
    with pytest.raises(FillError, match='all 127 markers are lost'):
        fill_lost(np.full(254, np.nan), REFERENCE)


def test_a_reference_of_another_size_is_refused():
    with pytest.raises(ValueError, match='127 markers but a reference of 7'):
        fill_lost(np.zeros(254), REFERENCE[:7])

"""Canonical order: centre, then hex rings counter-clockwise on screen from the +x corner, any
input order."""

import numpy as np
import pytest
from marker_tracker.ordering import (
    NEIGHBOUR_FACTOR,
    OrderingError,
    canonical_order,
    lattice_count,
    lattice_defect,
    nearest_neighbour_distances,
    ring_indices,
    rings_for,
)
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


def squeezed_dome(n_markers, rotation, angle=1.15):
    """A dome whose outer ring sits ``angle`` rad round the tip: the rim's radial spacing is
    cos(angle) (0.41 at 1.15 rad) of the centre's, as on a real TacTip's image."""
    spacing = 30.0 if n_markers < 200 else 18.0
    rings = 6 if n_markers < 200 else 10
    return dome_positions(n_markers, (320.0, 240.0), spacing, rings * spacing / angle, rotation)


@pytest.mark.parametrize('n_markers,rotation', [(127, 0.0), (127, -20.0), (331, 14.0)])
def test_order_on_a_squeezed_dome_follows_the_lattice_not_hop_counts(n_markers, rotation):
    truth = squeezed_dome(n_markers, rotation)
    rim = nearest_neighbour_distances(truth)[-6 * (6 if n_markers < 200 else 10) :]
    assert np.median(rim) < 0.65 * nearest_neighbour_distances(truth)[0]  # really squeezed
    rng = np.random.default_rng(7)
    perm = rng.permutation(n_markers)
    observed = truth[perm] + rng.normal(0, 0.3, truth.shape)
    np.testing.assert_array_equal(perm[canonical_order(observed, n_markers)], np.arange(n_markers))
    assert lattice_defect(truth) is None
    rings = ring_indices(truth, 0)
    assert [int((rings == k).sum()) for k in range(3)] == [1, 6, 12]


def test_a_real_domes_rim_breaks_nearest_neighbour_links_but_not_the_lattice():
    """On this dome a rim pin's tangential neighbours lie beyond 1.4 x its nearest-neighbour
    distance: the links round the outer ring that hop-count rings (the old rule) relied on
    break, and the lattice is still accepted."""
    truth = squeezed_dome(127, 5.0)
    nn = nearest_neighbour_distances(truth)
    tangential = np.hypot(*(truth[91] - truth[92]))  # two neighbours of the outer ring
    assert tangential > NEIGHBOUR_FACTOR * np.sqrt(nn[91] * nn[92])
    assert lattice_defect(truth) is None


def test_defects_that_noise_makes_are_named():
    truth = squeezed_dome(127, 0.0, angle=0.8)
    spacing = nearest_neighbour_distances(truth)
    gap = np.delete(truth, [8, 9, 10], axis=0)
    assert 'ring 2 has 9 markers' in lattice_defect(gap)
    bent = truth.copy()
    bent[20] += 0.38 * spacing[20]  # a pin well off its lattice lines
    assert lattice_defect(bent) is not None
    flat = hex_lattice(127, 20.0)
    r = np.hypot(*flat.T)
    # Rings 3-4 squeezed to 0.4 of the spacing inside and outside them: no dome does that.
    wavy = np.interp(r, [0, 40, 80, 120], [0, 40, 56, 100]) / np.maximum(r, 1e-9)
    wavy = 300.0 + flat * np.where(r > 0, wavy, 1.0)[:, None]
    assert 'squeezes towards the rim but one ring goes 1.41 times' in lattice_defect(wavy)


@pytest.mark.parametrize('n_markers', [127, 331])
@pytest.mark.parametrize('spread', [1.3, 1.73, 2.0])
def test_a_rim_spread_as_a_camera_inside_the_dome_sees_it_is_accepted(n_markers, spread):
    """Some TacTips' cameras see the pins spread towards the rim (the real 127-pin frame of
    issue 22: nearest-neighbour spacing 11.3 px at the centre, 19.6 at the rim): the check
    accepts a smooth monotone profile either way, with 3 % jitter and pixel noise."""
    rng = np.random.default_rng(int(10 * spread) + n_markers)
    flat = hex_lattice(n_markers, 10.0) + rng.normal(0.0, 0.3, (n_markers, 2))
    u = np.hypot(*flat.T)[:, None] / np.hypot(*flat.T).max()
    truth = 128.0 + flat * (1.0 + (spread - 1.0) * u**2) + rng.normal(0, 0.2, flat.shape)
    rings = rings_for(n_markers)
    nn = nearest_neighbour_distances(truth)
    assert np.median(nn[-6 * rings :]) > (0.8 + 0.3 * spread) * np.median(nn[:7])  # spread
    perm = rng.permutation(n_markers)
    order = canonical_order(truth[perm], n_markers)
    np.testing.assert_array_equal(perm[order], np.arange(n_markers))
    assert lattice_defect(truth[perm][order]) is None
    assert lattice_count(truth[perm]) == (n_markers, f'rings 0-{rings} full ({n_markers} pins)')
    assert lattice_count(truth[: n_markers - 3])[0] == 1 + 3 * rings * (rings - 1)  # rim short


def test_extra_blobs_on_one_side_that_pull_the_median_off_the_centre_pin():
    truth = dome_positions(127, (320.0, 240.0), spacing=28.0, dome_radius=200.0)
    rng = np.random.default_rng(0)
    glare = np.column_stack([rng.uniform(540, 630, 30), rng.uniform(20, 460, 30)])
    observed = np.vstack([truth, glare])
    median = np.median(observed, axis=0)
    assert np.argmin(np.hypot(*(observed - median).T)) != 0  # the median is nearer pin 1
    np.testing.assert_array_equal(canonical_order(observed, 127), np.arange(127))


@pytest.mark.parametrize('n_markers', [127, 331])
@pytest.mark.parametrize('angle', [1.2, 1.3, 1.4])
def test_a_rim_squeezed_to_a_fifth_of_the_centres_spacing_is_ordered_and_accepted(
    n_markers, angle
):
    """Up to 1.4 rad round the dome (the rim's radial spacing cos 1.4 = 0.17 of the centre's,
    the real 127-pin TacTip's), with 3 % pin jitter, a tilted camera and pixel noise: the
    lattice growth must not extrapolate the squeeze."""
    rng = np.random.default_rng(int(10 * angle) + n_markers)
    rings = 6 if n_markers < 200 else 10
    dome = 100.0 / np.sin(angle)
    spacing = dome * angle / rings
    jitter = rng.normal(0.0, 0.03 * spacing, (n_markers, 2))
    truth = dome_positions(n_markers, (128.0, 128.0), spacing, dome, 17.0, jitter)
    axis = np.array([np.cos(0.6), np.sin(0.6)])
    truth -= 0.05 * ((truth - 128.0) @ axis)[:, None] * axis  # one axis 0.95 of the other
    rim = nearest_neighbour_distances(truth)[-6 * rings :]
    assert np.median(rim) < (0.55 if angle > 1.3 else 0.8) * nearest_neighbour_distances(truth)[0]
    perm = rng.permutation(n_markers)
    observed = truth[perm] + rng.normal(0, 0.2, truth.shape)
    order = canonical_order(observed, n_markers)
    np.testing.assert_array_equal(perm[order], np.arange(n_markers))
    assert lattice_defect(observed[order]) is None

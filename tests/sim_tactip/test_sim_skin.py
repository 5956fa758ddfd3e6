"""Marker layout and order, camera, and the soft-skin displacement model."""

import math

import numpy as np
import pytest
from sim_tactip.skin import IMAGE_HEIGHT, IMAGE_WIDTH, SkinGeometry, conform, hex_layout


def test_canonical_marker_order():
    layout = hex_layout(0.003, 6)
    assert layout.shape == (127, 2)
    np.testing.assert_allclose(layout[0], 0.0)
    starts = [1, 7, 19, 37, 61, 91]
    for ring, start in enumerate(starts, 1):
        # Each ring starts at its corner on the +x axis ...
        np.testing.assert_allclose(layout[start], [ring * 0.003, 0.0], atol=1e-12)
        # ... and goes counter-clockwise (towards +y).
        assert layout[start + 1][1] > 0
        size = 6 * ring
        ring_points = layout[start : start + size]
        hex_radius = np.max(
            np.abs(
                ring_points
                @ np.array([[math.cos(a), math.sin(a)] for a in np.radians([30, 90, 150])]).T
            ),
            axis=1,
        )
        np.testing.assert_allclose(hex_radius, ring * 0.003 * math.sqrt(3) / 2, atol=1e-12)
    # Nearest neighbours are one pitch apart.
    distances = np.linalg.norm(layout[:, None] - layout[None], axis=2)
    np.fill_diagonal(distances, np.inf)
    np.testing.assert_allclose(distances.min(axis=1), 0.003, atol=1e-12)


def test_reference_markers_inside_the_image_and_centred():
    skin = SkinGeometry()
    ref = skin.reference
    centre = np.array([IMAGE_WIDTH / 2, IMAGE_HEIGHT / 2])
    assert np.linalg.norm(ref[0] - centre) < 3
    radius = np.linalg.norm(ref - centre, axis=1)
    assert radius.max() < 230
    # Camera convention: sensor +x is image +u, sensor +y is image -v.
    assert ref[1][0] > ref[0][0] + 20
    quarter = 1 + int(
        np.argmin(np.linalg.norm(hex_layout(0.003, 1)[1:] - [0.0015, 0.0026], axis=1))
    )
    assert skin.reference[quarter][1] < skin.reference[0][1] - 10


def test_conform_rounds_sharp_features_only():
    step = 1e-5
    x = np.arange(-0.005, 0.005, step)
    wedge = 0.01 - 1.7 * np.abs(x)
    flat = np.full_like(x, 0.01)
    np.testing.assert_allclose(conform(flat, step, 0.002), flat)
    rounded = conform(wedge, step, 0.002)
    assert rounded.max() == pytest.approx(0.01, abs=2e-5)
    assert np.all(rounded >= wedge - 1e-9)
    # Curvature at the crest is about 1 / conform_radius, not infinite.
    centre = len(x) // 2
    curvature = (
        -(rounded[centre + 50] - 2 * rounded[centre] + rounded[centre - 50]) / (50 * step) ** 2
    )
    assert curvature == pytest.approx(1 / 0.002, rel=0.1)


def test_four_mm_press_moves_markers_like_a_real_tactip(exact_sim):
    config = exact_sim.config
    peaks = []
    for k in range(1, 10):
        displacement, contact = exact_sim.tap_batch(k, [0.0], [0.0], depth_mm=4.0)
        assert contact[0]
        peaks.append(np.abs(displacement).reshape(-1, 2).max())
    assert 5.0 < min(peaks) and max(peaks) < 25.0, peaks
    free, contact = exact_sim.tap_batch(1, [19.0], [0.0], depth_mm=4.0)
    assert not contact[0] and np.abs(free).max() == 0.0
    shallow, _ = exact_sim.tap_batch(5, [0.0], [0.0], depth_mm=2.0)
    deep, _ = exact_sim.tap_batch(5, [0.0], [0.0], depth_mm=4.0)
    assert np.linalg.norm(deep) > 1.5 * np.linalg.norm(shallow) > 0
    assert config.surface_z > 0


def test_markers_move_away_from_the_ridge(exact_sim):
    """Ridge along sensor y at x = 0: markers at +x move to +u, those at -x to -u."""
    displacement, _ = exact_sim.tap_batch(5, [0.0], [0.0])
    du = displacement.reshape(-1, 2)[:, 0]
    layout = hex_layout(0.003, 6)
    band = np.abs(layout[:, 1]) < 0.006
    right = band & (layout[:, 0] > 0.002) & (layout[:, 0] < 0.010)
    left = band & (layout[:, 0] < -0.002) & (layout[:, 0] > -0.010)
    assert np.all(du[right] > 0.5) and np.all(du[left] < -0.5)

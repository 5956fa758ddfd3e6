"""The generated stimulus meshes in PyBullet, the labels, and scene validation."""

import itertools
import math

import numpy as np
import pytest
from sim_tactip.scene import PyBulletScene, SceneConfig, SceneError, extrude, ridge_section


@pytest.fixture(scope='module')
def world():
    scene = PyBulletScene(SceneConfig.load())
    yield scene
    scene.close()


def test_shared_scene_file_matches_the_contract():
    config = SceneConfig.load()
    assert config.surface_z == pytest.approx(0.010)
    assert [config.crest_x(k) for k in range(1, 10)] == pytest.approx(
        [(k - 5) * 0.070 for k in range(1, 10)]
    )
    assert config.initial_pose['z'] == pytest.approx(config.surface_z + 0.020)


def test_lroc_labels_are_equally_spaced_and_match_radii():
    config = SceneConfig.load()
    labels = np.array([config.lroc(k) for k in range(1, 10)])
    np.testing.assert_allclose(np.diff(labels), math.log10(2), atol=1e-12)
    assert config.lroc(5) == pytest.approx(math.log10(config.radii[4] * 1e3))


def test_rays_find_every_crest_at_surface_height(world):
    config = world.config
    for k in range(1, 10):
        x = config.crest_x(k)
        heights = world.surface_heights(np.full(3, x), np.array([-0.05, 0.0, 0.05]))
        np.testing.assert_allclose(heights, config.surface_z, atol=2e-6)
        # Symmetric about the crest, lower off it (except the flat stimulus 9).
        side = world.surface_heights(np.array([x - 0.003, x + 0.003]), 0.0)
        assert side[0] == pytest.approx(side[1], abs=2e-6)
        assert (side[0] < config.surface_z - 1e-5) == (k != 9)
        radius = config.radii[k - 1]
        if radius > 0.006:
            # Still on the crest arc 3 mm out: the mesh is the stated radius.
            assert config.surface_z - side[0] == pytest.approx(
                radius - math.sqrt(radius**2 - 0.003**2), abs=3e-6
            )


def test_sharper_ridges_fall_away_faster(world):
    config = world.config
    drops = [
        config.surface_z - world.surface_heights(np.array([config.crest_x(k) + 0.002]), 0.0)[0]
        for k in range(1, 10)
    ]
    assert all(a > b for a, b in itertools.pairwise(drops))
    assert drops[8] == pytest.approx(0.0, abs=1e-6)


def test_off_plate_rays_miss(world):
    assert world.surface_heights(np.array([1.0]), 0.0)[0] == -np.inf


def test_tip_contact_from_closest_points(world):
    config = world.config
    radius = config.tip_radius
    x5 = config.crest_x(5)
    assert world.tip_penetration((x5, 0, config.surface_z + radius + 0.001)) == 0.0
    depth = world.tip_penetration((x5, 0, config.surface_z - 0.004 + radius))
    assert depth == pytest.approx(0.004, abs=2e-4)


def test_mesh_is_a_closed_prism():
    config = SceneConfig.load()
    vertices, indices = extrude(ridge_section(config, 3), config.ridge_length)
    triangles = indices.reshape(-1, 3)
    edges = {}
    for tri in triangles:
        for a, b in ((tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0])):
            key = tuple(sorted((int(a), int(b))))
            edges[key] = edges.get(key, 0) + 1
    assert set(edges.values()) == {2}, 'every edge is shared by two triangles'
    assert vertices[:, 1].min() == pytest.approx(-config.ridge_length / 2)


def test_bad_scene_values_are_refused(tmp_path):
    with pytest.raises(SceneError, match='9 radii'):
        SceneConfig(radii=(0.001, 0.002))
    with pytest.raises(SceneError, match='flat'):
        SceneConfig(radii=(0.001,) * 9)
    bad = tmp_path / 'scene.yaml'
    bad.write_text('scene:\n  colour: blue\n')
    with pytest.raises(SceneError, match='unknown scene keys'):
        SceneConfig.load(bad)
    with pytest.raises(SceneError, match='cannot read'):
        SceneConfig.load(tmp_path / 'missing.yaml')
    for stimulus in (0, 10, 2.5, True):
        with pytest.raises(SceneError, match='unknown stimulus'):
            SceneConfig.load().crest_x(stimulus)

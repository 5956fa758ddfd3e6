"""The stimulus plate model: geometry, LROC labels, folding, pose <-> label, the installed file."""

import math
import os
import subprocess
import sys

import numpy as np
import pytest
from tactile_common.plate import N_STIMULI, Plate, PlateError, default_scene_path, fold_labels


@pytest.fixture(scope='module')
def plate():
    return Plate.load()


def test_the_installed_scene_file_is_found_without_the_workspace_root():
    """From any directory and without TACTILE_WS_ROOT, the file comes from share/ (ament index)."""
    env = {k: v for k, v in os.environ.items() if k != 'TACTILE_WS_ROOT'}
    code = 'from tactile_common.plate import default_scene_path; print(default_scene_path())'
    out = subprocess.run(
        [sys.executable, '-c', code], env=env, cwd='/', capture_output=True, text=True, check=True
    ).stdout.strip()
    assert out.endswith('share/tactile_common/config/sim_scene.yaml'), out
    assert os.path.exists(out)
    assert default_scene_path().exists()


def test_crests_blocks_and_lroc_labels(plate):
    assert [plate.crest_x(k) for k in (1, 5, 9)] == pytest.approx([-0.28, 0.0, 0.28])
    assert plate.block(6) == pytest.approx((0.04, 0.10))
    lrocs = plate.lrocs
    assert len(lrocs) == N_STIMULI
    # log10(radius / mm) for 2..8 (radii double: equal steps of log10 2), 1 and 9 continue it.
    assert lrocs[4] == pytest.approx(1.0)
    assert np.diff(lrocs) == pytest.approx(np.full(8, math.log10(2.0)))
    assert plate.stimulus_for_lroc(lrocs[2] + 0.1) == 3


@pytest.mark.parametrize('bad', [0, 10, 2.5, True, '3', None])
def test_unknown_stimuli_are_refused(plate, bad):
    with pytest.raises(PlateError, match='unknown stimulus'):
        plate.crest_x(bad)


@pytest.mark.parametrize(
    'yaw_deg,position,folded',
    [
        (0, 2, 0),
        (90, 2, -90),
        (-90, 2, -90),
        (135, 2, -45),
        (-135, -2, 45),
        (179, 2, -1),
        (360, 2, 0),
        (-270, 2, 90 - 180),
    ],
)
def test_orientation_folds_into_plus_minus_90_negating_position_per_half_turn(
    yaw_deg, position, folded
):
    """Each half turn folded away negates the position: (p, theta) = (-p, theta +/- 180 deg)."""
    half_turns = round((yaw_deg - folded) / 180)
    expected_position = -position if half_turns % 2 else position
    assert fold_labels(position, yaw_deg) == pytest.approx((expected_position, folded))


def test_folding_arrays_matches_folding_each_value():
    rng = np.random.default_rng(3)
    position, orientation = rng.uniform(-15, 15, 50), rng.uniform(-400, 400, 50)
    folded_p, folded_o = fold_labels(position, orientation)
    assert np.all((folded_o >= -90) & (folded_o < 90))
    for i in range(50):
        one = fold_labels(position[i], orientation[i])
        assert (folded_p[i], folded_o[i]) == pytest.approx(one)


def test_pose_to_label_and_back(plate):
    x, yaw = plate.tap_target(7, -4.5, 30.0)
    assert (x, yaw) == pytest.approx((0.14 - 0.0045, math.radians(30)))
    label = plate.label(x, yaw)
    assert label.stimulus == 7
    assert (label.position_mm, label.orientation_deg) == pytest.approx((-4.5, 30.0))
    assert label.lroc == pytest.approx(plate.lroc(7))
    # a half turn later the same tap, folded back into [-90, 90) with the position negated
    turned = plate.label(x, yaw + math.pi)
    assert (turned.position_mm, turned.orientation_deg) == pytest.approx((4.5, 30.0))
    # the stimulus can be given: the position is then from its crest, however far
    assert plate.label(0.0, 0.0, stimulus=6).position_mm == pytest.approx(-70.0)


def test_a_target_beyond_the_stimulus_block_is_refused(plate):
    assert plate.tap_target(9, 30.0, 0.0)[0] == pytest.approx(0.31)
    with pytest.raises(PlateError, match="beyond stimulus 5's block"):
        plate.tap_target(5, 30.5, 0.0)
    with pytest.raises(PlateError, match='finite'):
        plate.tap_target(5, math.nan, 0.0)


def test_stimulus_at_x(plate):
    assert plate.stimulus_at(0.034) == 5
    assert plate.stimulus_at(0.036) == 6
    assert plate.stimulus_at(0.035 - 0.0001, within_block=True) is None  # the gap between blocks
    assert plate.stimulus_at(5.0) == 9
    assert plate.stimulus_at(5.0, within_block=True) is None


def test_bad_files_and_values_are_clear(tmp_path):
    with pytest.raises(PlateError, match='cannot read scene file'):
        Plate.load(tmp_path / 'missing.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('scene: {spacing: 0.07}\n')
    with pytest.raises(PlateError, match=r"unknown scene keys \['spacing'\]"):
        Plate.load(bad)
    bad.write_text('scene: {stimulus_half_width: 0.04}\n')
    with pytest.raises(PlateError, match='must not overlap'):
        Plate.load(bad)
    with pytest.raises(PlateError, match='9 radii'):
        Plate(radii=(0.001, 0.0))
    # the simulated tip's section is the simulator's business, not the plate's
    ok = tmp_path / 'ok.yaml'
    ok.write_text('scene: {surface_z: 0.012}\nsensor: {tip_radius: 0.02}\n')
    assert Plate.load(ok).surface_z == 0.012

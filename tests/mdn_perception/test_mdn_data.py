"""Loading inputs and labels, and the paper's no-aliasing subsets."""

import numpy as np
import pytest
from mdn_perception.data import QUANTITIES, aliasing_mask, load_xy, no_aliasing_mask
from tactile_common.dataset import DatasetError, DatasetWriter, load_dataset

LABELS = {
    'stimulus': np.array([1, 2, 3, 4, 8, 9, 5, 5, 4]),
    'position_mm': np.array([0.0, 4.0, -5.0, 5.5, -9.5, 0.0, 10.0, 10.5, -12.0]),
}


def test_no_aliasing_for_position_and_orientation_drops_flat_stimulus_and_far_taps():
    expected = [True, True, True, True, True, False, True, False, False]
    for name in ('position', 'orientation'):
        assert no_aliasing_mask(LABELS, name).tolist() == expected


def test_no_aliasing_for_curvature_drops_sharp_stimuli_and_taps_beyond_5_mm():
    expected = [False, False, False, False, False, True, False, False, False]
    assert no_aliasing_mask(LABELS, 'curvature').tolist() == expected


def test_aliasing_set_is_everything_and_unknown_quantity_is_named():
    assert aliasing_mask(LABELS).all() and aliasing_mask(LABELS, 'curvature').all()
    with pytest.raises(ValueError, match='position, orientation, curvature'):
        no_aliasing_mask(LABELS, 'depth')


def test_load_xy_reads_inputs_and_the_quantitys_column(tmp_path):
    path = tmp_path / 'taps.h5'
    rng = np.random.default_rng(0)
    with DatasetWriter(path, n_markers=127) as writer:
        writer.append(
            rng.normal(size=(4, 254)),
            [1.0, 2.0, 3.0, 4.0],
            [10.0, 20.0, 30.0, 40.0],
            [0.1, 0.2, 0.3, 0.4],
            [1, 2, 3, 9],
            [True] * 4,
        )
        writer.finish()
    x, y = load_xy(path, 'orientation')
    assert x.shape == (4, 254) and x.dtype == np.float32
    np.testing.assert_allclose(y, [10, 20, 30, 40])
    _, lroc = load_xy(path, QUANTITIES['curvature'].name)
    np.testing.assert_allclose(lroc, [0.1, 0.2, 0.3, 0.4], rtol=1e-6)
    labels = load_dataset(path)
    assert no_aliasing_mask(labels, 'position').tolist() == [True, True, True, False]
    with pytest.raises(DatasetError, match='does not exist'):
        load_xy(tmp_path / 'missing.h5', 'position')

"""The data-set format: round trip, resume, and clear errors for bad files."""

import json
import os

import h5py
import numpy as np
import pytest
from tactile_common.dataset import DatasetError, DatasetWriter, load_dataset, partial_path

N_MARKERS = 127


def batch(rows, start=0):
    rng = np.random.default_rng(start)
    return dict(
        displacement=rng.normal(size=(rows, 2 * N_MARKERS)),
        position_mm=np.arange(start, start + rows) * 0.5,
        orientation_deg=np.linspace(-90, 90, rows),
        lroc=np.full(rows, 1.5),
        stimulus=np.arange(rows) % 9 + 1,
        contact=np.arange(rows) % 2 == 0,
    )


def test_round_trip_and_atomic_publish(tmp_path):
    path = tmp_path / 'taps.h5'
    with DatasetWriter(
        path, attrs={'source': 'sim', 'seed': 7, 'params_json': {'depth_mm': 4.0}}
    ) as writer:
        writer.append(**batch(10))
        writer.append(**batch(5, start=10))
        assert writer.n_written == 15
        assert not path.exists() and os.path.exists(partial_path(path))
        writer.finish()
    assert path.exists() and not os.path.exists(partial_path(path))
    data = load_dataset(path)
    assert len(data) == 15 and data.n_markers == N_MARKERS
    assert data.displacement.dtype == np.float32 and data.displacement.shape == (15, 254)
    assert data.stimulus.dtype == np.int16 and data.contact.dtype == np.bool_
    expected = np.concatenate([batch(10)['position_mm'], batch(5, 10)['position_mm']])
    np.testing.assert_allclose(data.position_mm, expected)
    np.testing.assert_allclose(data.displacement[:10], batch(10)['displacement'], rtol=1e-6)
    assert data.attrs['complete'] is True and data.attrs['seed'] == 7
    assert data.attrs['source'] == 'sim' and data.params == {'depth_mm': 4.0}


def test_interrupted_run_is_not_loadable_and_resumes(tmp_path):
    path = tmp_path / 'taps.h5'
    writer = DatasetWriter(path, attrs={'seed': 3})
    writer.append(**batch(4))
    writer.close()
    with pytest.raises(DatasetError, match='does not exist.*partial'):
        load_dataset(path)
    with pytest.raises(DatasetError, match='incomplete'):
        load_dataset(partial_path(path))
    assert len(load_dataset(partial_path(path), allow_incomplete=True)) == 4
    with DatasetWriter(path, attrs={'seed': 3}, resume=True) as writer:
        assert writer.n_written == 4
        writer.append(**batch(3, start=4))
        writer.finish()
    data = load_dataset(path)
    np.testing.assert_allclose(data.position_mm, np.arange(7) * 0.5)


def test_rows_beyond_n_rows_are_dropped_on_resume(tmp_path):
    """A batch half-written when the process died does not survive a resume."""
    path = tmp_path / 'taps.h5'
    writer = DatasetWriter(path)
    writer.append(**batch(4))
    writer.close()
    with h5py.File(partial_path(path), 'r+') as handle:
        handle['displacement'].resize(6, axis=0)
        handle['position_mm'].resize(5, axis=0)
    with DatasetWriter(path, resume=True) as writer:
        assert writer.n_written == 4
        writer.finish()
    assert len(load_dataset(path)) == 4


def test_resume_refuses_other_parameters(tmp_path):
    path = tmp_path / 'taps.h5'
    DatasetWriter(path, attrs={'seed': 1}).close()
    with pytest.raises(DatasetError, match="'seed'"):
        DatasetWriter(path, attrs={'seed': 2}, resume=True)
    with pytest.raises(DatasetError, match='markers'):
        DatasetWriter(path, n_markers=10, attrs={'seed': 1}, resume=True)


def test_without_resume_a_partial_is_started_again(tmp_path):
    path = tmp_path / 'taps.h5'
    writer = DatasetWriter(path)
    writer.append(**batch(4))
    writer.close()
    with DatasetWriter(path) as writer:
        assert writer.n_written == 0


def test_bad_batches_are_refused(tmp_path):
    with DatasetWriter(tmp_path / 'taps.h5') as writer:
        rows = batch(3)
        with pytest.raises(DatasetError, match=r'\(N, 254\)'):
            writer.append(**{**rows, 'displacement': np.zeros((3, 10))})
        with pytest.raises(DatasetError, match='lroc'):
            writer.append(**{**rows, 'lroc': np.zeros(2)})
        assert writer.n_written == 0


def test_unwritable_destination(tmp_path):
    with pytest.raises(DatasetError, match='does not exist'):
        DatasetWriter(tmp_path / 'missing' / 'taps.h5')
    with pytest.raises(DatasetError, match='source'):
        DatasetWriter(tmp_path / 'taps.h5', attrs={'source': 'dream'})


def test_malformed_files(tmp_path):
    with pytest.raises(DatasetError, match='does not exist'):
        load_dataset(tmp_path / 'nothing.h5')
    text = tmp_path / 'text.h5'
    text.write_text('not hdf5')
    with pytest.raises(DatasetError, match='not a readable HDF5'):
        load_dataset(text)
    foreign = tmp_path / 'foreign.h5'
    with h5py.File(foreign, 'w') as handle:
        handle['x'] = np.zeros(3)
    with pytest.raises(DatasetError, match='format_version'):
        load_dataset(foreign)
    path = tmp_path / 'taps.h5'
    with DatasetWriter(path) as writer:
        writer.append(**batch(2))
        writer.finish()
    with h5py.File(path, 'r+') as handle:
        del handle['lroc']
    with pytest.raises(DatasetError, match="'lroc' missing"):
        load_dataset(path)
    with h5py.File(path, 'r+') as handle:
        handle.attrs['format_version'] = 99
    with pytest.raises(DatasetError, match='format_version 99'):
        load_dataset(path)


def test_params_json_is_valid_json(tmp_path):
    path = tmp_path / 'taps.h5'
    with DatasetWriter(path, attrs={'params_json': json.dumps({'a': [1, 2]})}) as writer:
        writer.finish()
    data = load_dataset(path)
    assert len(data) == 0 and data.params == {'a': [1, 2]}


EXTRAS = {'pose_1': 'float', 'n_matched': 'int', 'image_name': 'str'}


def extra(rows, start=0):
    return {
        'pose_1': np.arange(start, start + rows) * 0.25,
        'n_matched': np.full(rows, 127),
        'image_name': [f'frame_{i:03d}.png' for i in range(start, start + rows)],
    }


def test_extra_columns_and_batch_attributes_round_trip_and_resume(tmp_path):
    path = tmp_path / 'rig.h5'
    with DatasetWriter(path, attrs={'source': 'images'}, extra_columns=EXTRAS) as writer:
        writer.append(**batch(4), extra=extra(4), attrs={'rows_done': 5})
    with DatasetWriter(
        path, attrs={'source': 'images'}, extra_columns=EXTRAS, resume=True
    ) as writer:
        assert writer.n_written == 4 and writer.attrs['rows_done'] == 5
        empty = {key: value[:0] for key, value in batch(1).items()}
        empty['displacement'] = np.empty((0, 2 * N_MARKERS))
        writer.append(**empty, extra=extra(0), attrs={'rows_done': 6})  # a batch of refusals
        writer.append(**batch(2, start=4), extra=extra(2, start=4), attrs={'rows_done': 8})
        writer.finish()
    data = load_dataset(path)
    assert len(data) == 6 and data.attrs['rows_done'] == 8 and data.attrs['source'] == 'images'
    assert sorted(data.extra) == sorted(EXTRAS)
    np.testing.assert_allclose(data.extra['pose_1'], np.arange(6) * 0.25)
    assert data.extra['n_matched'].dtype == np.int64
    assert list(data.extra['image_name']) == [f'frame_{i:03d}.png' for i in range(6)]


def test_extra_columns_are_checked(tmp_path):
    path = tmp_path / 'rig.h5'
    with pytest.raises(DatasetError, match='kind must be one of'):
        DatasetWriter(path, extra_columns={'x': 'complex'})
    with DatasetWriter(path, extra_columns=EXTRAS) as writer:
        with pytest.raises(DatasetError, match='extra columns must be exactly'):
            writer.append(**batch(2))
        with pytest.raises(DatasetError, match='must have shape'):
            writer.append(**batch(2), extra=extra(3))
    with pytest.raises(DatasetError, match='extra columns'):
        DatasetWriter(path, extra_columns={'pose_1': 'float'}, resume=True)


def test_a_file_without_extra_columns_reads_as_none(tmp_path):
    path = tmp_path / 'old.h5'
    with DatasetWriter(path) as writer:
        writer.append(**batch(3))
        writer.finish()
    with h5py.File(path, 'r') as handle:
        assert 'extra' not in handle  # the layout of files written before extra columns
    assert load_dataset(path).extra == {}


def test_require_finite_names_nan_lost_markers_and_how_to_fill_them(tmp_path):
    from tactile_common.dataset import require_finite

    rows = batch(4)
    rows['displacement'][1, 6:8] = np.nan  # marker 3 of tap 1
    rows['displacement'][2, [0, 1, 9]] = np.nan  # markers 0 and 4 of tap 2
    path = tmp_path / 'old.h5'
    with DatasetWriter(path, attrs={'source': 'recording'}) as writer:
        writer.append(**rows)
        writer.finish()
    data = load_dataset(path)
    assert data.n_filled is None  # not recorded in this set
    with pytest.raises(DatasetError, match='3 lost markers in 2 of 4 taps are NaN') as error:
        require_finite(data, path)
    assert 'mcap_to_dataset' in str(error.value) and 'n_filled' in str(error.value)
    rows['displacement'][:] = 0.0
    with DatasetWriter(path, extra_columns={'n_filled': 'int'}) as writer:
        writer.append(**rows, extra={'n_filled': [0, 1, 2, -1]})
        writer.finish()
    data = load_dataset(path)
    require_finite(data, path)  # finite: nothing to say
    assert data.n_filled.tolist() == [0, 1, 2, -1]

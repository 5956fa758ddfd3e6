"""generate_dataset: contents, determinism, resume after interruption, bad arguments."""

import json
import os

import numpy as np
import pytest
from sim_tactip.sim import NoiseModel, TacTipSim
from tactile_common.dataset import DatasetError, load_dataset, partial_path

from sim_tactip import generate_dataset

SMALL = ['--stimuli', '2,5-6', '--taps-per-stimulus', '60', '--batch', '25', '--quiet']


def generate(tmp_path, name, *extra):
    path = tmp_path / name
    code = generate_dataset.main(SMALL + ['--out', str(path), *extra])
    return code, path


def test_dataset_contents(tmp_path):
    code, path = generate(tmp_path, 'a.h5', '--seed', '4')
    assert code == 0 and not os.path.exists(partial_path(path))
    d = load_dataset(path)
    assert len(d) == 180 and d.displacement.shape == (180, 254)
    assert d.attrs['source'] == 'sim' and d.attrs['seed'] == 4 and d.attrs['complete']
    assert sorted(np.unique(d.stimulus)) == [2, 5, 6]
    assert np.all(np.abs(d.position_mm) <= 15) and np.all(np.abs(d.orientation_deg) <= 90)
    config = TacTipSim(seed=0).config
    for k in (2, 5, 6):
        np.testing.assert_allclose(d.lroc[d.stimulus == k], config.lroc(k), rtol=1e-6)
    params = d.params
    assert params['depth_mm'] == 4.0 and params['scene']['surface_z'] == 0.010
    assert params['noise']['marker_sigma_px'] == NoiseModel().marker_sigma_px
    json.dumps(params)


def test_same_seed_same_data_other_seed_other_data(tmp_path):
    _, a = generate(tmp_path, 'a.h5', '--seed', '4')
    _, b = generate(tmp_path, 'b.h5', '--seed', '4')
    _, c = generate(tmp_path, 'c.h5', '--seed', '5')
    da, db, dc = load_dataset(a), load_dataset(b), load_dataset(c)
    np.testing.assert_array_equal(da.displacement, db.displacement)
    np.testing.assert_array_equal(da.position_mm, db.position_mm)
    assert not np.allclose(da.position_mm, dc.position_mm)


def test_interrupted_run_resumes_to_the_same_file(tmp_path, monkeypatch):
    _, whole = generate(tmp_path, 'whole.h5', '--seed', '7')
    real = TacTipSim.tap_batch
    calls = {'n': 0}

    def flaky(self, *args, **kwargs):
        calls['n'] += 1
        if calls['n'] == 5:
            raise KeyboardInterrupt
        return real(self, *args, **kwargs)

    monkeypatch.setattr(TacTipSim, 'tap_batch', flaky)
    code, path = generate(tmp_path, 'resumed.h5', '--seed', '7')
    assert code == 130
    assert not path.exists(), 'nothing claims to be complete'
    assert (
        load_dataset(partial_path(path), allow_incomplete=True).attrs['n_rows']
        == 25 + 25 + 10 + 25
    )
    with pytest.raises(DatasetError):
        load_dataset(partial_path(path))
    monkeypatch.setattr(TacTipSim, 'tap_batch', real)
    # Resuming with other parameters is refused, the same command finishes it.
    code, _ = generate(tmp_path, 'resumed.h5', '--seed', '8')
    assert code == 2 and not path.exists()
    code, _ = generate(tmp_path, 'resumed.h5', '--seed', '7')
    assert code == 0
    a, b = load_dataset(whole), load_dataset(path)
    np.testing.assert_array_equal(a.displacement, b.displacement)
    np.testing.assert_array_equal(a.orientation_deg, b.orientation_deg)
    np.testing.assert_array_equal(a.contact, b.contact)


@pytest.mark.parametrize(
    'args, message',
    [
        (['--stimuli', '0-3'], 'unknown stimulus 0'),
        (['--stimuli', '10'], 'unknown stimulus 10'),
        (['--stimuli', 'two'], 'bad stimulus list'),
        (['--depth-mm', '-1'], 'must be >= 0'),
        (['--depth-mm', 'nan'], 'must be >= 0'),
        (['--taps-per-stimulus', '-5'], 'positive integer'),
        (['--position-range-mm', '40'], 'position-range'),
    ],
)
def test_bad_arguments_give_a_clear_error_and_no_file(tmp_path, capsys, args, message):
    out = tmp_path / 'bad.h5'
    try:
        code = generate_dataset.main(['--out', str(out), '--quiet', *args])
    except SystemExit as exit_:
        code = exit_.code
    assert code == 2
    assert message in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize('where', ['missing/dir/x.h5', '/proc/sim_tactip_test.h5', 'is_a_dir'])
def test_unwritable_output_is_refused(tmp_path, capsys, where):
    target = tmp_path / where if not where.startswith('/') else where
    if where == 'is_a_dir':
        os.mkdir(target)
    code = generate_dataset.main(['--out', str(target), '--quiet', '--taps-per-stimulus', '5'])
    assert code == 2
    assert 'error' in capsys.readouterr().err
    assert not os.path.isfile(target) and not os.path.exists(partial_path(target))


def test_existing_output_needs_overwrite(tmp_path, capsys):
    code, path = generate(tmp_path, 'a.h5', '--seed', '1')
    assert code == 0
    code, _ = generate(tmp_path, 'a.h5', '--seed', '2')
    assert code == 2 and 'already exists' in capsys.readouterr().err
    assert load_dataset(path).attrs['seed'] == 1
    code, _ = generate(tmp_path, 'a.h5', '--seed', '2', '--overwrite')
    assert code == 0 and load_dataset(path).attrs['seed'] == 2


def test_tap_api_and_its_errors():
    with TacTipSim(seed=11) as sim:
        tap = sim.tap(5, 2.0, 30.0)
        assert tap.shape == (254,) and tap.dtype == np.float32 and sim.last_contact
        assert np.abs(tap).max() > 5
        for bad, message in [
            ((10, 0.0, 0.0), 'unknown stimulus'),
            ((5, 0.0, 0.0, -1.0), 'depth'),
            ((5, 30.0, 0.0), 'position'),
            ((5, float('nan'), 0.0), 'finite'),
        ]:
            with pytest.raises(ValueError, match=message):
                sim.tap(*bad)
        with pytest.raises(ValueError, match='finite'):
            sim.set_pose(0.0, float('inf'), 0.0, 0.0)


def test_pose_path_and_fast_path_agree():
    """tap() casts rays at the pose, tap_batch() reuses a ray-cast profile: same model."""
    with TacTipSim(seed=0, noise=NoiseModel.none()) as sim:
        for k, p, o in [(1, 3.0, 10.0), (4, -8.0, -75.0), (7, 12.0, 45.0), (9, -14.0, 90.0)]:
            slow = sim.tap(k, p, o)
            fast, contact = sim.tap_batch(k, [p], [o])
            np.testing.assert_allclose(slow, fast[0], atol=0.02)
            assert sim.last_contact == contact[0]


def test_determinism_of_the_sim_under_a_seed():
    def run(seed):
        with TacTipSim(seed=seed) as sim:
            sim.set_pose(0.001, 0.0, 0.0062, 0.2)
            return (
                sim.marker_positions(),
                sim.render(),
                sim.tap_batch(3, [1.0, -4.0], [5.0, 60.0])[0],
            )

    a, b, c = run(5), run(5), run(6)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[0], c[0]) and not np.array_equal(a[1], c[1])

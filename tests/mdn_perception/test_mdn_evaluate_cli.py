"""The evaluate command: scores of trained models on any data set, tables, figures, JSON."""

import json

import numpy as np
import pytest
from mdn_perception.evaluate_cli import main, score_quantity
from mdn_perception.mixture import Mixture, difference
from mdn_perception.model_file import load_model
from mdn_perception.train_cli import main as train
from mdn_problems import ambiguous_problem
from tactile_common.dataset import DatasetWriter

from mdn_perception import evaluation as ev


def write_set(path, n=300, stimulus=None, nan_rows=0, n_markers=127, seed=0):
    x, y = ambiguous_problem(n=n, inputs=2 * n_markers, seed=seed)
    x[:nan_rows, 5] = np.nan
    if stimulus is None:
        stimulus = np.arange(n) % 9 + 1
    with DatasetWriter(path, n_markers=n_markers) as writer:
        writer.append(x, y, y * 10, np.full(n, 0.5), stimulus, np.ones(n, bool))
        writer.finish()
    return path


@pytest.fixture(scope='module')
def trained(tmp_path_factory):
    folder = tmp_path_factory.mktemp('evaluate')
    data = write_set(folder / 'train.h5')
    models = []
    for quantity in ('position', 'orientation'):
        out = folder / f'{quantity}.pt'
        argv = ['--data', str(data), '--quantity', quantity, '--out', str(out), '--quiet']
        assert train(argv + ['--epochs', '3', '--units', '8', '--hidden-layers', '1']) == 0
        models.append(out)
    return folder, models


def test_scores_of_a_known_mixture():
    truth = np.zeros(10)
    means = np.arange(10, dtype=float)  # errors 0..9; the wide ones (last) have the big errors
    sigmas = np.linspace(0.1, 5.0, 10)
    mixture = Mixture(np.ones((10, 1)), means[:, None], sigmas[:, None])
    labels = {'position_mm': np.arange(10.0), 'stimulus': np.repeat([1.0, 2.0], 5)}
    scores = score_quantity(mixture, truth, labels, bins=2)
    assert scores['mae_mode'] == pytest.approx(4.5)
    assert scores['rms_mode'] == pytest.approx(np.sqrt(np.mean(means**2)))
    assert scores['mae_mode_reject_10pct'] == pytest.approx(4.0)  # the tap of error 9 goes
    assert scores['mae_mode_reject_50pct_by_std'] == pytest.approx(2.0)
    assert scores['rejection']['entropy']['mae_mode'][0] == scores['mae_mode_reject_10pct']
    assert scores['binned']['position_mm']['count'] == [5, 5]
    assert scores['binned']['position_mm']['mae'] == pytest.approx([2.0, 7.0])
    assert scores['binned']['stimulus']['values'] == [1.0, 2.0]
    assert 0.0 <= scores['coverage_50'] <= scores['coverage_90'] <= 1.0
    assert 'mae_mode_wrap' not in scores


def test_wrap_aware_orientation_errors():
    truth = np.array([89.0, -89.0])
    mixture = Mixture(np.ones((2, 1)), np.array([[-89.0], [89.0]]), np.ones((2, 1)))
    scores = score_quantity(mixture, truth, {}, wrap_period=180.0)
    assert scores['mae_mode'] == pytest.approx(178.0)
    assert scores['mae_mode_wrap'] == pytest.approx(2.0)


def test_binned_errors_and_kept_after_rejecting():
    error = np.array([1.0, -2.0, 3.0, -4.0])
    kept = ev.kept_after_rejecting(error, np.array([4.0, 3.0, 2.0, 1.0]), 0.5)
    assert sorted(kept.tolist()) == [-4.0, 3.0]
    binned = ev.binned_errors(error, np.array([0.0, 0.1, 0.9, 1.0]), bins=2)
    assert binned.count.tolist() == [2, 2] and binned.mae.tolist() == [1.5, 3.5]
    with pytest.raises(ValueError, match='fraction'):
        ev.kept_after_rejecting(error, error, 1.0)


def test_cli_json_tables_and_figures_match_the_models(tmp_path, trained, capsys):
    folder, models = trained
    test = write_set(tmp_path / 'test.h5', n=200, seed=1)
    out = tmp_path / 'report'
    argv = ['--data', str(test), '--out', str(out), '--json']
    assert main(argv + [a for m in models for a in ('--model', str(m))]) == 0
    captured = capsys.readouterr()
    results = json.loads(captured.out)  # stdout holds the JSON object alone
    assert set(results) == {'position', 'orientation'}
    for quantity in results:
        for key in ('mae_mode', 'rms_mode', 'mae_mean', 'rms_mean', 'nll', 'coverage_50'):
            assert np.isfinite(results[quantity][key]), (quantity, key)
        assert 'mae_mode_reject_10pct' in results[quantity]
        assert 'mae_mode_reject_90pct_by_std' in results[quantity]
        assert set(results[quantity]['binned']) >= {'position_mm', 'stimulus'}
    assert 'mae_mode_wrap' in results['orientation']
    # The figures agree with the model's own predictions.
    model = load_model(models[0])
    x, y = ambiguous_problem(n=200, inputs=254, seed=1)
    expected = ev.mae(difference(model.predict(x).mode(), y))
    assert results['position']['mae_mode'] == pytest.approx(expected, rel=1e-5)
    assert 'MAE mode' in captured.err
    table = (out / 'evaluation.md').read_text()
    assert '| position | mm | 200 |' in table and 'after rejecting' in table
    assert json.loads((out / 'evaluation.json').read_text())['position']['taps'] == 200
    for quantity in results:
        assert (out / f'{quantity}.png').read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_rig_data_without_stimuli_and_with_lost_markers(tmp_path, trained, capsys):
    _, models = trained
    data = write_set(tmp_path / 'rig.h5', n=100, stimulus=np.zeros(100, int), nan_rows=7)
    assert main(['--model', str(models[0]), '--data', str(data), '--json']) == 0
    scores = json.loads(capsys.readouterr().out)['position']
    assert scores['taps'] == 93 and scores['skipped_non_finite_displacement'] == 7
    assert 'stimulus' not in scores['binned']


@pytest.mark.parametrize('case', ['markers', 'twice', 'corrupt', 'missing'])
def test_unusable_input_exits_2_with_the_reason(tmp_path, trained, capsys, case):
    _, models = trained
    data = write_set(tmp_path / 'test.h5', n=50)
    model_args = ['--model', str(models[0])]
    if case == 'markers':
        data = write_set(tmp_path / 'small.h5', n=50, n_markers=10)
        message = 'inputs'
    elif case == 'twice':
        model_args += ['--model', str(models[0])]
        message = 'two models of position'
    elif case == 'corrupt':
        bad = tmp_path / 'bad.pt'
        bad.write_bytes(models[0].read_bytes()[:100])
        model_args = ['--model', str(bad)]
        message = 'bad.pt'
    else:
        data = tmp_path / 'nothing.h5'
        message = 'nothing.h5'
    assert main(model_args + ['--data', str(data)]) == 2
    assert message in capsys.readouterr().err

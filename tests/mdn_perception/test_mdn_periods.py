"""A label's period, declared once with the data set: train keeps it, the model file stores it,
evaluate measures errors modulo it, the predictor wraps with it; files without one keep 180 deg."""

import json

import numpy as np
import pytest
from mdn_perception.data import dataset_period, default_period
from mdn_perception.evaluate_cli import EvaluationError, evaluate
from mdn_perception.model_file import (
    MAGIC,
    ModelFileError,
    header_period,
    load_model,
    read_header,
    read_period,
    save_model,
)
from mdn_perception.predictor_core import PredictorCore
from mdn_perception.train_cli import main as train
from mdn_perception.training import TrainConfig, train_model
from tactile_common.dataset import DatasetWriter, load_dataset, period_attrs

N_MARKERS = 4
TINY = ['--epochs', '3', '--units', '8', '--hidden-layers', '1', '--quiet']
TINY += ['--l2', '1.0', '--patience', '5', '--lr', '1e-3']  # no built-in search here


def edge_set(path, periods=None, n=240, seed=0):
    """Taps of a straight edge: orientation over +/-180 deg, read from two inputs (cos, sin)."""
    rng = np.random.default_rng(seed)
    angle = rng.uniform(-180.0, 180.0, n)
    x = rng.normal(scale=0.05, size=(n, 2 * N_MARKERS)).astype(np.float32)
    x[:, 0] += 5 * np.cos(np.radians(angle))
    x[:, 1] += 5 * np.sin(np.radians(angle))
    with DatasetWriter(path, n_markers=N_MARKERS, attrs=period_attrs(periods)) as writer:
        writer.append(x, rng.uniform(-5, 5, n), angle, np.full(n, 0.5), np.ones(n), np.ones(n))
        writer.finish()
    return path


def test_the_declaration_is_stored_with_the_set(tmp_path):
    data = load_dataset(edge_set(tmp_path / 'edge.h5', {'orientation_deg': 360.0}))
    assert data.periods == {'orientation_deg': 360.0}
    assert dataset_period(data, 'orientation') == 360.0
    assert dataset_period(data, 'position') is None
    linear = load_dataset(edge_set(tmp_path / 'lin.h5', {'orientation_deg': None}))
    assert dataset_period(linear, 'orientation') is None


def test_a_set_without_a_declaration_keeps_180_deg(tmp_path):
    data = load_dataset(edge_set(tmp_path / 'old.h5'))
    assert 'periods_json' not in data.attrs and data.periods == {}
    assert dataset_period(data, 'orientation') == default_period('orientation') == 180.0


@pytest.mark.parametrize('mode', ['linear', 'wrap'])
def test_train_saves_the_sets_period_in_the_model_file(tmp_path, mode, capsys):
    data = edge_set(tmp_path / 'edge.h5', {'orientation_deg': 360.0})
    out = tmp_path / 'orientation.pt'
    argv = ['--data', str(data), '--quantity', 'orientation', '--out', str(out)]
    assert train(argv + TINY + ['--orientation-mode', mode]) == 0
    assert ', period 360 deg,' in capsys.readouterr().out
    assert read_header(out)['period'] == 360.0 and read_period(out) == 360.0
    model = load_model(out)
    assert model.label_period == 360.0
    # A wrap-aware model wraps its output every 360 deg; the paper's linear one does not.
    assert model.period == (360.0 if mode == 'wrap' else None)
    assert model.predict(np.zeros((1, 2 * N_MARKERS))).period == model.period


def test_an_old_model_file_without_a_period_gets_180_deg(tmp_path):
    data = edge_set(tmp_path / 'old.h5')
    out = tmp_path / 'orientation.pt'
    argv = ['--data', str(data), '--quantity', 'orientation', '--out', str(out)]
    assert train(argv + TINY) == 0
    raw = out.read_bytes()
    header_line = raw[len(MAGIC) :].split(b'\n', 1)
    header = json.loads(header_line[0])
    assert header['period'] == 180.0
    del header['period']  # as a file written before periods were stored
    old = tmp_path / 'old.pt'
    old.write_bytes(MAGIC + json.dumps(header).encode() + b'\n' + header_line[1])
    assert read_period(old) == 180.0 and load_model(old).label_period == 180.0
    assert header_period({'quantity': 'position'}) is None
    with pytest.raises(ModelFileError, match='not a positive number'):
        header_period({'quantity': 'orientation', 'period': -3})


def test_evaluate_reports_errors_modulo_the_models_period(tmp_path):
    folder = tmp_path
    edge = edge_set(folder / 'edge.h5', {'orientation_deg': 360.0})
    ridge = edge_set(folder / 'ridge.h5', {'orientation_deg': 180.0})
    out = folder / 'orientation.pt'
    argv = ['--data', str(edge), '--quantity', 'orientation', '--out', str(out)]
    assert train(argv + TINY + ['--orientation-mode', 'wrap']) == 0
    scores = evaluate([out], edge, progress=False)['orientation']
    assert scores['period'] == 360.0
    model = load_model(out)
    truth = load_dataset(edge).orientation_deg.astype(float)
    error = (model.predict(load_dataset(edge).displacement).mode() - truth + 180) % 360 - 180
    assert scores['mae_mode_wrap'] == pytest.approx(np.mean(np.abs(error)), rel=1e-5)
    with pytest.raises(EvaluationError, match='declares orientation_deg period 180'):
        evaluate([out], ridge, progress=False)


def test_the_predictor_wraps_with_the_model_files_period(tmp_path):
    x = np.random.default_rng(1).normal(size=(64, 2 * N_MARKERS)).astype(np.float32)
    config = TrainConfig(hidden_layers=1, units=8, epochs=2, orientation_mode='wrap')
    model, _ = train_model(config, x, x[:, 0] * 60.0, 'orientation', False, label_period=360.0)
    save_model(model, tmp_path / 'orientation.pt')
    core = PredictorCore.from_paths(str(tmp_path / 'orientation.pt'))
    assert core.models['orientation'].period == 360.0
    for row in range(8):
        (estimate,) = core.estimates(x[row : row + 1])[0]
        mixture = model.predict(x[row : row + 1])  # wraps every 360 deg
        assert estimate.mean == pytest.approx(np.radians(mixture.mean()[0]), abs=1e-5)
        assert estimate.std == pytest.approx(np.radians(mixture.std()[0]), rel=1e-4)

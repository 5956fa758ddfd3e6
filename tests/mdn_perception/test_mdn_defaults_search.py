"""train's built-in search: L2, learning rate and patience chosen on a validation split of the
training taps, printed, saved in the model file; --config and explicit flags win."""

import json

import numpy as np
import pytest
from mdn_perception.model_file import load_model
from mdn_perception.train_cli import main as train
from mdn_perception.training import (
    SEARCH_L2,
    SEARCH_LR,
    TrainConfig,
    patience_epochs,
    search_defaults,
    stopped_loss,
)
from mdn_problems import ambiguous_problem
from tactile_common.dataset import DatasetWriter

TINY = dict(hidden_layers=1, units=8, components=2, epochs=4)


@pytest.fixture(scope='module')
def data_file(tmp_path_factory):
    path = tmp_path_factory.mktemp('search') / 'taps.h5'
    x, y = ambiguous_problem(n=300, inputs=8)
    with DatasetWriter(path, n_markers=4) as writer:
        writer.append(x, y, y * 10, np.full(300, 0.5), np.ones(300), np.ones(300, bool))
        writer.finish()
    return path


def test_stopped_loss_reads_a_shorter_patience_off_a_longer_run():
    curve = [5.0, 4.0, 4.5, 4.6, 4.7, 3.0, 3.5]
    assert stopped_loss(curve, 3) == (4.0, 1)  # epochs 2-4 do not improve: stopped at 4
    assert stopped_loss(curve, 4) == (3.0, 5)
    assert stopped_loss(curve, 100) == (3.0, 5)


def test_patience_is_steps_turned_into_epochs_of_the_data_sets_size():
    config = TrainConfig()  # batch 256, 10 % validation
    assert patience_epochs(1000, 9000, config) == 33  # 8100 rows: 31 batches an epoch
    assert patience_epochs(1000, 3700, config) == 77  # 3330 rows: 13 batches
    assert patience_epochs(10, 9000, config) == 5  # never fewer than 5 epochs
    assert patience_epochs(1000, 300, config) == 160  # one step an epoch: at most 160


def test_the_search_tries_each_l2_then_the_learning_rates_and_picks_the_lowest_loss():
    x, y = ambiguous_problem(n=300, inputs=8)
    result = search_defaults(TrainConfig(**TINY), x, y, 'position', progress=False)
    tried = result['tried']
    pairs = sorted({(row['l2'], row['lr']) for row in tried})
    assert len(pairs) == len(SEARCH_L2) + len(SEARCH_LR) - 1
    assert {l2 for l2, _ in pairs} == set(SEARCH_L2)
    (chosen,) = [row for row in tried if row['chosen']]
    assert result['chosen'] == {k: chosen[k] for k in ('l2', 'lr', 'patience')}
    assert chosen['val_loss'] <= min(row['val_loss'] for row in tried) + 0.01
    assert all(row['epochs'] <= TINY['epochs'] for row in tried)


def test_only_the_settings_nobody_gave_are_searched():
    x, y = ambiguous_problem(n=300, inputs=8)
    base = TrainConfig(**TINY, l2=0.5, patience=7)
    result = search_defaults(base, x, y, 'position', searched=('lr',), progress=False)
    assert result['chosen'].keys() == {'lr'}
    assert {(row['l2'], row['patience']) for row in result['tried']} == {(0.5, 7)}
    with pytest.raises(ValueError, match='not'):
        search_defaults(base, x, y, 'position', searched=('units',), progress=False)


def test_train_prints_the_table_and_saves_it_in_the_model_file(tmp_path, data_file, capsys):
    out = tmp_path / 'p.pt'
    argv = ['--data', str(data_file), '--quantity', 'position', '--out', str(out), '--quiet']
    argv += ['--epochs', '4', '--units', '8', '--hidden-layers', '1']
    assert train(argv) == 0
    printed = capsys.readouterr().out
    assert 'built-in search on 300 training taps' in printed and '<- chosen' in printed
    model = load_model(out)
    search = model.hyperparameter_search
    assert search is not None and len(search['tried']) >= len(SEARCH_L2)
    for name, value in search['chosen'].items():
        assert model.config[name] == value


@pytest.mark.parametrize(
    'extra', [['--l2', '0.3', '--lr', '0.002', '--patience', '9'], ['--no-search'], 'config']
)
def test_config_flags_and_no_search_skip_it(tmp_path, data_file, capsys, extra):
    out = tmp_path / 'p.pt'
    argv = ['--data', str(data_file), '--quantity', 'position', '--out', str(out), '--quiet']
    argv += ['--epochs', '2', '--units', '8', '--hidden-layers', '1']
    if extra == 'config':
        config = tmp_path / 'best.json'
        config.write_text(json.dumps({'dropout': 0.0}))
        extra = ['--config', str(config)]
    assert train(argv + extra) == 0
    assert 'built-in search' not in capsys.readouterr().out
    model = load_model(out)
    assert model.hyperparameter_search is None
    expected = (0.3, 0.002, 9) if '--l2' in extra else (1.0, 1e-3, 30)
    assert (model.config['l2'], model.config['lr'], model.config['patience']) == expected

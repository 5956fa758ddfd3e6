"""The train command: flags over --config over defaults, a saved model, clear errors."""

import json

import numpy as np
import pytest
from mdn_perception.model_file import load_model
from mdn_perception.train_cli import main
from mdn_problems import ambiguous_problem
from tactile_common.dataset import DatasetWriter


@pytest.fixture(scope='module')
def data_file(tmp_path_factory):
    path = tmp_path_factory.mktemp('data') / 'taps.h5'
    x, y = ambiguous_problem(n=300, inputs=254)
    stimulus = np.arange(300) % 9 + 1
    with DatasetWriter(path, n_markers=127) as writer:
        writer.append(x, y, y * 10, np.full(300, 0.5), stimulus, np.ones(300, bool))
        writer.finish()
    return path


def test_train_writes_a_model_with_config_and_flags_merged(tmp_path, data_file, capsys):
    config = tmp_path / 'best.json'
    config.write_text(json.dumps({'config': {'units': 8, 'hidden_layers': 1, 'dropout': 0.2}}))
    out = tmp_path / 'orientation.pt'
    argv = ['--data', str(data_file), '--quantity', 'orientation', '--out', str(out)]
    argv += ['--config', str(config), '--units', '12', '--epochs', '2', '--kind', 'nn', '--quiet']
    assert main(argv) == 0
    model = load_model(out, quantity='orientation', input_length=254)
    assert model.kind == 'nn'
    assert (model.config['units'], model.config['hidden_layers'], model.config['dropout']) == (
        12,
        1,
        0.2,
    )
    printed = capsys.readouterr().out
    assert 'nn orientation: 300 taps, 2 epochs' in printed and 'deg' in printed


def test_no_aliasing_subset_trains_on_fewer_taps(tmp_path, data_file, capsys):
    out = tmp_path / 'p.pt'
    argv = ['--data', str(data_file), '--quantity', 'position', '--out', str(out), '--quiet']
    assert main(argv + ['--subset', 'no-aliasing', '--epochs', '1', '--units', '4']) == 0
    summary = capsys.readouterr().out.strip().splitlines()[-1]
    taps = int(summary.split(': ')[1].split(' taps')[0])
    assert 0 < taps < 300


@pytest.mark.parametrize(
    'extra, message',
    [
        (['--dropout', '2'], 'dropout'),
        (['--config', '/nonexistent/best.json'], 'cannot read --config'),
    ],
)
def test_bad_input_exits_2_with_the_reason(tmp_path, data_file, capsys, extra, message):
    argv = ['--data', str(data_file), '--quantity', 'position', '--out', str(tmp_path / 'm.pt')]
    assert main(argv + extra) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / 'm.pt').exists()


def test_missing_data_exits_2(tmp_path, capsys):
    argv = ['--data', str(tmp_path / 'none.h5'), '--quantity', 'position', '--out', 'x.pt']
    assert main(argv) == 2
    assert 'does not exist' in capsys.readouterr().err


def lossy_set(path, nan: bool):
    """A 'images' set whose lost markers were filled (n_filled column), or left NaN (old)."""
    x, y = ambiguous_problem(n=200, inputs=254)
    lost = np.zeros((200, 127), bool)
    lost[::3, 100:110] = True
    n_filled = lost.sum(axis=1)
    if nan:
        x = np.where(np.repeat(lost, 2, axis=1), np.nan, x)
    with DatasetWriter(
        path, n_markers=127, attrs={'source': 'images'}, extra_columns={'n_filled': 'int'}
    ) as writer:
        writer.append(
            x,
            y,
            y,
            np.ones(200),
            np.full(200, 5),
            np.ones(200, bool),
            extra={'n_filled': n_filled},
        )
        writer.finish()


def test_a_set_with_filled_lost_markers_trains_as_it_is(tmp_path, capsys):
    data = tmp_path / 'filled.h5'
    lossy_set(data, nan=False)
    argv = ['--data', str(data), '--quantity', 'position', '--out', str(tmp_path / 'p.pt')]
    assert main(argv + ['--epochs', '1', '--units', '4', '--quiet']) == 0
    assert 'mdn position: 200 taps' in capsys.readouterr().out  # none dropped


def test_an_old_set_with_nan_lost_markers_is_refused_saying_how_to_fill_it(tmp_path, capsys):
    data = tmp_path / 'old.h5'
    lossy_set(data, nan=True)
    argv = ['--data', str(data), '--quantity', 'position', '--out', str(tmp_path / 'p.pt')]
    assert main(argv + ['--epochs', '1', '--quiet']) == 2
    error = capsys.readouterr().err
    assert '670 lost markers in 67 of 200 taps are NaN' in error
    assert 'images_to_dataset' in error and 'fills them' in error
    assert not (tmp_path / 'p.pt').exists()


def test_a_missing_model_folder_is_made_before_training(tmp_path, data_file, capsys):
    out = tmp_path / 'models' / 'lab' / 'position.pt'
    argv = ['--data', str(data_file), '--quantity', 'position', '--out', str(out), '--quiet']
    assert main(argv + ['--epochs', '1', '--units', '4', '--no-search']) == 0
    assert load_model(out, quantity='position', input_length=254).kind == 'mdn'


def test_an_out_path_under_a_file_exits_2_before_training(tmp_path, data_file, capsys):
    blocker = tmp_path / 'not_a_folder'
    blocker.write_text('')
    argv = ['--data', str(data_file), '--quantity', 'position', '--quiet']
    assert main(argv + ['--out', str(blocker / 'position.pt'), '--epochs', '1']) == 2
    assert 'error:' in capsys.readouterr().err

"""Bayesian optimisation: logmod, the shared study, failed trials, and the optimize CLI."""

import json
import math
import os
import subprocess
import sys

import numpy as np
import optuna
import pytest
import torch
from mdn_perception.model_file import load_model
from mdn_perception.optimize import (
    OptimizeError,
    StudySpec,
    logmod,
    redacted_url,
    run_trials,
    storage_url,
    summary,
)
from mdn_perception.optimize_cli import main as optimize_main
from mdn_perception.train_cli import main as train_main
from optuna.trial import TrialState
from tactile_common.dataset import DatasetWriter

from mdn_perception import optimize

torch.set_num_threads(1)
optuna.logging.set_verbosity(optuna.logging.WARNING)


def _tiny_xy(n=60, seed=0):
    """Displacements that are a smooth bump moving with position: something to learn."""
    rng = np.random.default_rng(seed)
    position = rng.uniform(-10.0, 10.0, n)
    centres = np.linspace(-10.0, 10.0, 127)
    bump = np.exp(-0.5 * ((position[:, None] - centres) / 3.0) ** 2)
    x = np.repeat(bump, 2, axis=1) + 0.01 * rng.normal(size=(n, 254))
    return x.astype(np.float32), position


@pytest.fixture
def tiny_h5(tmp_path):
    x, position = _tiny_xy()
    n = len(position)
    path = tmp_path / 'tiny.h5'
    rng = np.random.default_rng(1)
    with DatasetWriter(path, n_markers=127) as writer:
        writer.append(
            x,
            position,
            rng.uniform(-90, 90, n),
            rng.uniform(-1, 1, n),
            rng.integers(1, 10, n),
            np.ones(n, bool),
        )
        writer.finish()
    return path


def test_logmod_is_the_papers_transform():
    assert logmod(0.0) == 0.0
    assert logmod(math.e - 1) == pytest.approx(1.0)
    assert logmod(-(math.e - 1)) == pytest.approx(-1.0)
    values = [-1e6, -3.0, -0.5, 0.0, 0.2, 7.0, 1e9]
    assert [logmod(v) for v in values] == sorted(logmod(v) for v in values)


def test_storage_urls():
    assert storage_url('studies/x.db') == 'sqlite:///' + os.path.abspath('studies/x.db')
    assert storage_url('postgresql://u:p@host/db') == 'postgresql://u:p@host/db'
    assert 'secret' not in redacted_url('postgresql://user:secret@host:5432/optuna')
    assert 'host:5432/optuna' in redacted_url('postgresql://user:secret@host:5432/optuna')


def test_a_storage_that_cannot_be_opened_is_a_clear_error(tmp_path):
    missing = tmp_path / 'no' / 'such' / 'dir' / 'study.db'
    with pytest.raises(OptimizeError, match='cannot open the Optuna storage'):
        optimize.open_storage(str(missing), attempts=1)


def _spec(tmp_path, kind='gp', trials=4, **kwargs):
    base = {'inducing_points': 20} if kind == 'gp' else {'epochs': 2, 'patience': 1}
    return StudySpec(
        kind=kind,
        quantity='position',
        storage=str(tmp_path / 'study.db'),
        study_name='s',
        trials=trials,
        base=base,
        **kwargs,
    )


def test_a_failing_or_nan_trial_is_recorded_as_failed_and_the_study_goes_on(tmp_path, monkeypatch):
    real_loss = optimize.validation_loss
    calls = []

    def flaky_loss(model, x, y):
        calls.append(1)
        if len(calls) == 2:
            return float('nan')
        if len(calls) == 3:
            raise RuntimeError('singular matrix, say')
        return real_loss(model, x, y)

    monkeypatch.setattr(optimize, 'validation_loss', flaky_loss)
    x, y = _tiny_xy()
    study = run_trials(_spec(tmp_path, trials=5), x, y, sampler_seed=0, progress=False)
    states = [t.state for t in study.get_trials()]
    assert len(states) == 5
    assert states[1] == states[2] == TrialState.FAIL
    assert states.count(TrialState.COMPLETE) == 3
    result = summary(study)
    assert result['trials']['complete'] == 3 and result['trials']['fail'] == 2
    assert result['params'].keys() == {'kernel', 'lengthscale'}
    assert math.isfinite(result['best_validation_loss'])


def test_a_study_refuses_a_worker_with_other_data_or_settings(tmp_path):
    x, y = _tiny_xy()
    run_trials(_spec(tmp_path, trials=1), x, y, progress=False)
    with pytest.raises(OptimizeError, match='data_sha256'):
        run_trials(_spec(tmp_path, trials=2), x, y + 1.0, progress=False)
    with pytest.raises(OptimizeError, match='kind'):
        run_trials(_spec(tmp_path, kind='nn', trials=2), x, y, progress=False)
    with pytest.raises(OptimizeError, match='split_seed'):
        run_trials(_spec(tmp_path, trials=2, split_seed=5), x, y, progress=False)


def test_trials_count_toward_one_total_across_runs(tmp_path):
    x, y = _tiny_xy()
    first = run_trials(_spec(tmp_path, trials=2), x, y, progress=False)
    assert len(first.get_trials()) == 2
    second = run_trials(_spec(tmp_path, trials=3), x, y, progress=False)
    assert [t.number for t in second.get_trials()] == [0, 1, 2]
    again = run_trials(_spec(tmp_path, trials=3), x, y, progress=False)
    assert len(again.get_trials()) == 3


def test_an_enqueued_trial_is_run_and_counts_toward_the_total(tmp_path):
    x, y = _tiny_xy()
    spec = _spec(tmp_path, trials=1)
    study = optimize.open_study(spec, x, y)
    study.enqueue_trial({'kernel': 'matern32', 'lengthscale': 7.0})
    study = run_trials(spec, x, y, progress=False)
    (trial,) = study.get_trials()
    assert trial.state == TrialState.COMPLETE
    assert trial.params == {'kernel': 'matern32', 'lengthscale': 7.0}


def test_summary_of_a_study_without_a_completed_trial_is_an_error(tmp_path, monkeypatch):
    monkeypatch.setattr(optimize, 'validation_loss', lambda *args: float('nan'))
    x, y = _tiny_xy()
    study = run_trials(_spec(tmp_path, trials=2), x, y, progress=False)
    with pytest.raises(OptimizeError, match='no completed trial'):
        summary(study)


def _worker(h5, db, trials, *extra):
    command = [
        sys.executable,
        '-m',
        'mdn_perception.optimize_cli',
        '--data',
        str(h5),
        '--quantity',
        'position',
        '--kind',
        'gp',
        '--storage',
        str(db),
        '--study',
        'shared',
        '--trials',
        str(trials),
        '--quiet',
        '--set',
        'inducing_points=20',
        *extra,
    ]
    env = {**os.environ, 'OMP_NUM_THREADS': '1'}
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env)


def test_two_worker_processes_share_one_sqlite_study(tiny_h5, tmp_path):
    total = 16  # enough work (6 trials GP-sampled) that neither worker does it all alone
    db = tmp_path / 'shared.db'
    workers = [_worker(tiny_h5, db, total, '--sampler-seed', str(seed)) for seed in (1, 2)]
    outputs = [w.communicate(timeout=240)[0].decode() for w in workers]
    for worker, output in zip(workers, outputs, strict=True):
        assert worker.returncode == 0, output
    study = optuna.load_study(study_name='shared', storage=storage_url(str(db)))
    trials = study.get_trials()
    numbers = [t.number for t in trials]
    assert len(numbers) == len(set(numbers))
    real = [t for t in trials if not t.user_attrs.get('surplus')]
    assert sorted(t.number for t in real) == list(range(total))
    assert all(t.state == TrialState.COMPLETE for t in real)
    # both workers ran trials of the one study; their random start-up trials differ (later,
    # GP-sampled ones may well agree on a boundary of the space)
    ran_by = [t.user_attrs['worker'] for t in real]
    assert len(set(ran_by)) == 2, f'trial workers in order: {ran_by}'
    startup = [t for t in real if t.number < optimize.STARTUP_TRIALS]
    assert len({tuple(sorted(t.params.items())) for t in startup}) == optimize.STARTUP_TRIALS


def test_cli_retrains_the_best_and_writes_model_and_params(tiny_h5, tmp_path, capsys):
    db = tmp_path / 'cli.db'
    out = tmp_path / 'best.pt'
    args = ['--data', str(tiny_h5), '--quantity', 'position', '--kind', 'gp']
    args += ['--storage', str(db), '--trials', '3', '--quiet', '--set', 'inducing_points=20']
    assert optimize_main([*args, '--out', str(out)]) == 0
    printed = capsys.readouterr().out
    assert 'best trial' in printed and 'mm^2' in printed
    params = json.loads((tmp_path / 'best.json').read_text())
    assert params['kind'] == 'gp' and params['trials']['complete'] == 3
    assert params['study'] == 'gp-position-aliasing'
    model = load_model(out)
    assert model.kind == 'gp' and model.config['kernel'] == params['params']['kernel']
    assert model.config['lengthscale'] == pytest.approx(params['params']['lengthscale'])
    x, _ = _tiny_xy(n=5, seed=9)
    mixture = model.predict(x)
    assert mixture.means.shape == (5, 1) and np.all(mixture.sigmas > 0)
    # --trials 0 on the finished study only retrains; bad settings are clear errors
    out.unlink()
    again = ['--storage', str(db), '--trials', '0', '--quiet', '--set', 'inducing_points=20']
    assert optimize_main([*args[:6], *again, '--out', str(out)]) == 0
    assert (
        out.exists()
        and len(
            optuna.load_study(
                study_name='gp-position-aliasing', storage=storage_url(str(db))
            ).get_trials()
        )
        == 3
    )
    capsys.readouterr()
    fresh = ['--storage', str(tmp_path / 'other.db'), '--quiet']
    assert optimize_main([*args[:6], *fresh, '--set', 'no_such_field=1']) == 1
    assert 'no_such_field' in capsys.readouterr().err
    assert optimize_main([*args[:6], *fresh, '--set', 'lengthscale=3']) == 1
    assert 'chosen by the optimisation' in capsys.readouterr().err


def test_train_optimize_reuses_the_study_and_its_json_feeds_train_config(
    tiny_h5, tmp_path, capsys
):
    out = tmp_path / 'nn.pt'
    argv = ['--data', str(tiny_h5), '--quantity', 'position', '--out', str(out), '--quiet']
    fixed = ['--epochs', '2', '--patience', '1', '--batch-size', '16']
    study = ['--storage', str(tmp_path / 'train.db'), '--trials', '2']
    assert train_main([*argv, '--optimize', '--kind', 'nn', *fixed, *study]) == 0
    result = json.loads((tmp_path / 'nn.json').read_text())
    assert result['base'] == {'epochs': 2, 'patience': 1, 'batch_size': 16}
    assert result['config']['kind'] == 'nn' and result['config']['epochs'] == 2
    assert load_model(out).config['units'] == result['params']['units']
    # the optimisation's JSON is a --config for a plain train run
    again = tmp_path / 'again.pt'
    assert (
        train_main([*argv[:-3], '--out', str(again), '--config', str(tmp_path / 'nn.json')]) == 0
    )
    assert load_model(again).config['units'] == result['params']['units']
    capsys.readouterr()
    # a GP takes no epochs, with or without --optimize
    assert train_main([*argv, '--optimize', '--kind', 'gp', '--epochs', '2', *study]) == 2
    assert 'bad fixed setting' in capsys.readouterr().err
    assert train_main([*argv, '--kind', 'gp', '--epochs', '2']) == 2
    assert 'unknown field(s) epochs' in capsys.readouterr().err


def test_a_gp_optimisation_json_retrains_through_train_config(tiny_h5, tmp_path, capsys):
    args = ['--data', str(tiny_h5), '--quantity', 'position', '--quiet']
    study = ['--storage', str(tmp_path / 'gp.db'), '--trials', '2', '--kind', 'gp']
    params = tmp_path / 'gp.json'
    fixed = ['--set', 'inducing_points=20']
    assert optimize_main([*args, *study, *fixed, '--params-out', str(params)]) == 0
    best = json.loads(params.read_text())['params']
    out = tmp_path / 'gp.pt'
    assert train_main([*args, '--config', str(params), '--out', str(out)]) == 0
    assert 'gp position: 60 taps, 20 inducing points' in capsys.readouterr().out
    model = load_model(out)
    assert (model.config['kernel'], model.config['lengthscale']) == (
        best['kernel'],
        best['lengthscale'],
    )


def test_result_json_is_written_whole_with_ordinary_permissions(tmp_path):
    path = tmp_path / 'sub' / 'best.json'
    optimize.write_json_atomic(path, {'params': {'units': 12}})
    assert json.loads(path.read_text()) == {'params': {'units': 12}}
    mask = os.umask(0)
    os.umask(mask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~mask
    assert [p.name for p in path.parent.iterdir()] == ['best.json']

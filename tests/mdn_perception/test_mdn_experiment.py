"""The experiment: the paper's sets, the summary over runs, the table and the goals, and an
`experiment --quick`-style smoke run on a tiny simulated data set (tiny epochs and trials):
every file written, atomically, with finite and sane numbers."""

import json
import os

import numpy as np
import optuna
import pytest
from mdn_perception.data import no_aliasing_mask
from mdn_perception.experiment_learner import DEFAULT_PARAMS
from sim_tactip.generate_dataset import main as generate
from tactile_common.dataset import load_dataset

from mdn_perception import experiment as ex
from mdn_perception import experiment_cli, experiment_report

TINY = ['--trials', '2', '--epochs', '3', '--trial-epochs', '2', '--patience', '2']
TINY += ['--inducing-points', '40', '--threads', '1', '--no-progress']


@pytest.fixture(scope='module')
def tiny_sets(tmp_path_factory):
    """Train and test sets of 9 stimuli x 30 taps from different seeds (paths)."""
    folder = tmp_path_factory.mktemp('experiment_data')
    paths = {}
    for name, seed in (('train', '1'), ('test', '2')):
        paths[name] = str(folder / f'{name}.h5')
        arguments = ['--stimuli', '1-9', '--taps-per-stimulus', '30', '--seed', seed]
        assert generate(arguments + ['--out', paths[name], '--quiet']) == 0
    return paths


def test_sets_are_the_papers_subsets(tiny_sets):
    data = load_dataset(tiny_sets['train'])
    for quantity in ex.QUANTITY_NAMES:
        sets = ex.build_sets(data, quantity)
        clean = no_aliasing_mask(data, quantity)
        assert len(sets['aliasing']) == len(data)
        assert len(sets['no_aliasing']) == int(clean.sum()) < len(data)
        assert not sets['no_aliasing'].aliased.any()
        assert sets['aliasing'].aliased.sum() == int((~clean).sum())
    position = ex.build_sets(data, 'position')['no_aliasing']
    assert 9 not in position.stimulus
    curvature = ex.build_sets(data, 'curvature')['no_aliasing']
    assert set(curvature.stimulus) <= set(range(4, 10))
    np.testing.assert_array_equal(curvature.y, data.lroc[no_aliasing_mask(data, 'curvature')])


def _record(kind, run, rms, tests=('no_aliasing',)):
    scores = {'rms_mode': rms, 'target': {'reached': run == 0, 'rejection': 0.3}}
    scores['per_stimulus'] = {1: rms} if run == 0 else {2: rms}
    return {
        'quantity': 'position',
        'kind': kind,
        'train_set': 'no_aliasing',
        'run': run,
        'train_s': 1.0 + run,
        'tests': {test: dict(scores) for test in tests},
    }


def test_summary_is_mean_and_std_over_runs_and_keeps_missing_keys_apart():
    outcome = ex.Outcome(runs=[_record('mdn', 0, 1.0), _record('mdn', 1, 3.0)])
    entry = ex.summarise(outcome)['position']['mdn']
    scores = entry['no_aliasing->no_aliasing']
    assert scores['rms_mode'] == {'mean': 2.0, 'std': 1.0, 'n': 2, 'n_nan': 0}
    assert scores['target.reached'] == {'fraction_true': 0.5, 'n': 2}
    assert scores['target.rejection']['mean'] == pytest.approx(0.3)
    # a stimulus seen in one run only: its mean is over that run, the other counts as missing
    assert scores['per_stimulus.1'] == {'mean': 1.0, 'std': 0.0, 'n': 1, 'n_nan': 1}
    assert entry['train_s_no_aliasing']['mean'] == 1.5


def test_table_and_goals_from_a_summary():
    mean = {'mean': 1.5, 'std': 0.25, 'n': 10}
    summary = {
        'position': {
            'mdn': {
                'aliasing->no_aliasing': {'rms_mode': mean, 'coverage_90': {'mean': 0.9}},
                'aliasing->aliasing': {
                    'target.rejection': {'mean': 0.3},
                    'target.reached': {'fraction_true': 1.0},
                    'auc_entropy': {'mean': 0.9},
                },
            },
            'nn': {'aliasing->no_aliasing': {'rms_mode': {'mean': 1.9, 'std': 0.1, 'n': 10}}},
        }
    }
    markdown = experiment_report.table_markdown(summary)
    assert '| position (mm) | MDN5 | n/a | n/a | 1.50 ± 0.25 |' in markdown
    assert 'curvature' not in markdown
    csv_text = experiment_report.table_csv(summary)
    assert csv_text.splitlines()[0].startswith('quantity,error,unit,model,train_set,test_set')
    assert len(csv_text.splitlines()) == 3
    goals = {g['goal']: g for g in experiment_report.goals(summary, 12_000.0)}
    transfer = 'trained on aliasing, no-aliasing test: position RMS (mm)'
    assert goals[f'MDN5 {transfer}']['met'] is True  # 1.5 < 1.62
    assert goals[f'NN {transfer}']['met'] is False  # 1.9 > 1.81
    rejection = [g for name, g in goals.items() if 'to 0.7 mm' in name][0]
    assert rejection['value'] == 0.3 and rejection['met'] is True
    entropy = goals['MDN5 position model: ROC AUC of entropy for aliasing-subset taps']
    assert entropy['met'] is True
    coverage = [g for name, g in goals.items() if 'position, aliasing-trained' in name][0]
    assert coverage['met'] is True
    assert goals[next(n for n in goals if 'curvature RMS' in n)]['met'] is None
    assert [g for n, g in goals.items() if n.startswith('batch inference')][0]['met'] is True


def _finite_numbers(value):
    if isinstance(value, dict):
        for item in value.values():
            yield from _finite_numbers(item)
    elif isinstance(value, list):
        for item in value:
            yield from _finite_numbers(item)
    elif isinstance(value, float):
        yield value


def test_quick_experiment_writes_every_file_with_sane_numbers(tiny_sets, tmp_path):
    out = tmp_path / 'results' / 'tiny'
    arguments = ['--train', tiny_sets['train'], '--test', tiny_sets['test'], '--out', str(out)]
    assert experiment_cli.main(arguments + ['--quick', '--runs', '2'] + TINY) == 0
    names = set(os.listdir(out))
    pngs = {
        'gp_predictions.png',
        'nn_predictions.png',
        'mdn5_predictions_entropy.png',
        'mdn5_predictions_std.png',
        'decision_curves.png',
        'uncertainty_histograms.png',
    }
    assert pngs | {'README.md', 'table.csv', 'results.json', 'hyperparameters'} <= names
    assert os.listdir(out.parent) == ['tiny']  # no partial folder left beside it
    for png in pngs:
        assert (out / png).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    hyper = sorted(os.listdir(out / 'hyperparameters'))
    assert len(hyper) == 18 and 'orientation-mdn-aliasing.json' in hyper
    params = json.loads((out / 'hyperparameters' / 'position-nn-aliasing.json').read_text())
    assert set(params['params']) == set(DEFAULT_PARAMS['nn']) and params['trials']['complete'] == 2
    # every study's first trial is the default configuration, the second the sampler's
    storage = f"sqlite:///{out / 'studies.db'}"
    study = optuna.load_study(study_name='experiment-curvature-gp-aliasing', storage=storage)
    assert study.trials[0].params == DEFAULT_PARAMS['gp'] != study.trials[1].params

    results = json.loads((out / 'results.json').read_text())
    assert len(results['runs']) == 3 * 3 * 2 * 2
    table = experiment_report.table_rows(results['summary'])
    assert len(table) == 4 * 3 * 3  # 4 error rows x 3 models x 3 evaluations
    limits = {'position': 30.0, 'orientation': 180.0, 'curvature': 3.0}
    for row in table:
        assert row['runs'] == 2
        assert 0.0 < row['rms_mean'] < limits[row['quantity']], row
        assert np.isfinite(row['rms_std'])
    for record in results['runs']:
        for scores in record['tests'].values():
            assert 0.0 <= scores['coverage_50'] <= scores['coverage_90'] <= 1.0
            assert np.isfinite(scores['nll'])
            if 'auc_entropy' in scores:
                assert 0.0 <= scores['auc_entropy'] <= 1.0 and 0.0 <= scores['auc_std'] <= 1.0
    assert len(results['goals']) == 27
    assert all(isinstance(g['met'], bool | type(None)) for g in results['goals'])
    assert results['inference_taps_per_s_mdn_three_models'] > 0
    assert set(results['decision_curves_run0']) == set(ex.QUANTITY_NAMES)
    assert all(np.isfinite(v) or np.isnan(v) for v in _finite_numbers(results['summary']))

    readme = (out / 'README.md').read_text()
    assert readme.count('| position (mm) |') == 3 and '## Issue 10 goals' in readme
    assert readme.count('| curvature | MDN5 |') == 5  # uncertainty, timing, 3 coverage rows
    assert '## Training and inference times' in readme
    assert 'ros2 run mdn_perception experiment --train' in readme
    csv_lines = (out / 'table.csv').read_text().splitlines()
    assert len(csv_lines) == 1 + len(table)

    # an existing results folder is never overwritten without --overwrite
    before = (out / 'results.json').read_bytes()
    assert experiment_cli.main(arguments + ['--quick'] + TINY) == 1
    assert (out / 'results.json').read_bytes() == before


def test_an_interrupted_experiment_leaves_nothing_behind(tiny_sets, tmp_path, monkeypatch):
    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(experiment_cli.figures, 'prediction_grid', interrupt)
    out = tmp_path / 'results' / 'cut'
    arguments = ['--train', tiny_sets['train'], '--test', tiny_sets['test'], '--out', str(out)]
    small = ['--quantities', 'position', '--models', 'nn', '--runs', '1', '--trials', '0']
    assert experiment_cli.main(arguments + small + TINY[2:]) == 130
    assert os.listdir(out.parent) == []


def test_bad_arguments_and_data_are_refused_clearly(tiny_sets, tmp_path, capsys):
    arguments = ['--train', str(tmp_path / 'missing.h5'), '--test', tiny_sets['test']]
    assert experiment_cli.main(arguments + ['--out', str(tmp_path / 'r')] + TINY) == 1
    assert 'does not exist' in capsys.readouterr().err
    with pytest.raises(SystemExit):
        experiment_cli.main(['--train', 'a', '--test', 'b', '--out', 'c', '--models', 'svm'])


def test_a_shared_study_made_for_other_settings_is_refused(tiny_sets, tmp_path, capsys):
    storage = ['--storage', str(tmp_path / 'studies.db')]
    arguments = ['--train', tiny_sets['train'], '--test', tiny_sets['test']]
    arguments += ['--quantities', 'position', '--models', 'nn', '--runs', '1'] + storage
    assert experiment_cli.main(arguments + ['--out', str(tmp_path / 'a')] + TINY) == 0
    longer = [*TINY, '--trial-epochs', '3']  # another BO budget: another problem
    assert experiment_cli.main(arguments + ['--out', str(tmp_path / 'b')] + longer) == 1
    assert 'made for another problem' in capsys.readouterr().err
    assert not (tmp_path / 'b').exists()

"""The experiment's core: the paper's sets, the summary over runs, the table and the goals."""

import numpy as np
import pytest
from mdn_perception.data import no_aliasing_mask
from sim_tactip.generate_dataset import main as generate
from tactile_common.dataset import load_dataset

from mdn_perception import experiment as ex
from mdn_perception import experiment_report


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

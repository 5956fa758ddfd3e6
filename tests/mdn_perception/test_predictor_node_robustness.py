"""The running predictor under bad input, floods and a start without models.

It stays up after hundreds of malformed messages and counts each by reason;
1000 taps sent at full speed get 1000 answers; with no model it waits, says so
on ~/status, and loads models that appear or that ``models`` is set to.
"""

import math
import shutil

import numpy as np
import pytest
from isolation import domain
from predictor_support import N_VALUES, Harness, train_tiny_models


@pytest.fixture(autouse=True)
def _domain(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain(47)))


def all_finite(prediction) -> bool:
    values = []
    for estimate in prediction.estimates:
        values += [estimate.mode, estimate.mean, estimate.std, estimate.entropy]
        values += list(estimate.mixture.weights) + list(estimate.mixture.means)
        if min(estimate.mixture.sigmas) <= 0:
            return False
        values += list(estimate.mixture.sigmas)
    return all(math.isfinite(v) for v in values)


def malformed(rng):
    """(kind, expected reason, displacement, n_markers or None) of every malformed kind."""
    good = rng.normal(size=N_VALUES).astype(np.float32)

    def with_values(index, value):
        tap = good.copy()
        tap[index] = value
        return tap

    return [
        ('short', 'wrong_length', good[:200], None),
        ('long', 'wrong_length', np.zeros(300), None),
        ('empty', 'wrong_length', np.zeros(0), None),
        ('nan', 'not_finite', with_values(3, np.nan), None),
        ('inf', 'not_finite', with_values(0, np.inf), None),
        ('minus_inf', 'not_finite', with_values(9, -np.inf), None),
        ('all_3e38', 'out_of_range', np.full(N_VALUES, 3e38), None),
        ('one_1e4', 'out_of_range', with_values(5, 1e4), None),
        ('all_1e6', 'out_of_range', np.full(N_VALUES, 1e6), None),
        ('negative_huge', 'out_of_range', np.full(N_VALUES, -3e38), None),
        ('mixed', 'not_finite', np.where(np.arange(N_VALUES) % 3, 3e38, np.nan), None),
        ('n_markers_mismatch', 'n_markers_mismatch', good, 100),
        ('spike', 'out_of_range', with_values(200, 50.0), None),
    ]


def test_fuzzed_predictor_stays_up_counts_every_refusal_and_answers_the_next_tap(ros, model_dir):
    harness = Harness(ros, models=str(model_dir))
    rng = np.random.default_rng(3)
    kinds = malformed(rng)
    expected = {}
    tap_id = 0
    for _ in range(20):  # 20 rounds of 13 kinds: 260 malformed messages
        for _, reason, displacement, n_markers in kinds:
            tap_id += 1
            harness.tap(tap_id, displacement, n_markers)
            expected[reason] = expected.get(reason, 0) + 1
    total = sum(expected.values())
    assert total >= 200 and len(kinds) >= 10
    values = harness.wait_status(lambda v: v.get('rejected.total') == str(total), timeout=30)
    for reason, count in expected.items():
        assert values[f'rejected.{reason}'] == str(count), reason
    assert 'rejected.internal_error' not in values
    assert harness.predictions == []
    harness.tap(tap_id + 1, rng.normal(size=N_VALUES))
    ros.wait_for(lambda: harness.predictions)
    harness.wait_status(lambda v: v.get('accepted.taps') == '1')
    assert [p.tap_id for p in harness.predictions] == [tap_id + 1]
    assert all_finite(harness.predictions[0])
    assert values['tap_id_gaps'] == '0'


def test_a_flood_of_1000_taps_gets_1000_answers(ros, model_dir):
    harness = Harness(ros, models=str(model_dir))
    rng = np.random.default_rng(4)
    x = rng.normal(size=(1000, N_VALUES)).astype(np.float32)
    for tap_id in range(1, 1001):
        harness.tap(tap_id, x[tap_id - 1])
    ros.wait_for(lambda: len(harness.predictions) >= 1000, timeout=60)
    values = harness.wait_status(lambda v: v.get('accepted.taps') == '1000')
    assert sorted(p.tap_id for p in harness.predictions) == list(range(1, 1001))
    assert (values['tap_id_gaps'], values['rejected.total']) == ('0', '0')


def test_gaps_in_tap_ids_are_counted(ros, model_dir):
    harness = Harness(ros, models=str(model_dir))
    for tap_id in (1, 2, 5, 6, 10):
        harness.tap(tap_id, np.zeros(N_VALUES))
    values = harness.wait_status(lambda v: v.get('accepted.taps') == '5')
    assert (values['tap_id_gaps'], values['taps_missing']) == ('2', '5')


def test_without_models_it_waits_says_so_and_loads_them_when_they_appear(ros, tmp_path):
    models = tmp_path / 'models'
    harness = Harness(ros, models=str(models), model_poll_s=0.2)
    status = harness.status[-1]
    values = harness.latest_status()
    assert values['models_loaded'] == 'false'
    assert status.level == status.WARN and status.message.startswith('no model')
    assert 'tactile_ws/demo.sh' in status.message and 'is missing' in status.message
    harness.tap(1, np.zeros(N_VALUES))
    values = harness.wait_status(lambda v: v.get('rejected.no_model') == '1')
    assert harness.predictions == []
    models.mkdir()
    train_tiny_models(models)  # the models appear one by one; each is loaded as it does
    values = harness.wait_status(lambda v: v['models'].count('.pt@') == 3)
    assert values['models_loaded'] == 'true' and values['models_error'] == ''
    harness.tap(2, np.zeros(N_VALUES))
    ros.wait_for(lambda: harness.predictions)
    assert [p.tap_id for p in harness.predictions] == [2]


def test_models_is_a_live_parameter_that_refuses_bad_paths(ros, model_dir, tmp_path):
    from rclpy.parameter import Parameter

    empty = tmp_path / 'empty'
    empty.mkdir()
    harness = Harness(ros, models=str(empty), model_poll_s=60.0)
    node = harness.node
    assert harness.latest_status()['models_loaded'] == 'false'
    broken = tmp_path / 'broken'
    broken.mkdir()
    (broken / 'position.pt').write_bytes(b'MDN-PERCEPTION-MODEL\n{')
    for bad, why in (
        (tmp_path / 'nowhere', 'missing'),
        (broken, 'truncated'),
        (empty, 'holds no'),
    ):
        (result,) = node.set_parameters([Parameter('models', value=str(bad))])
        assert not result.successful and why in result.reason and 'kept the old' in result.reason
        assert node.get_parameter('models').value == str(empty)
    chosen = tmp_path / 'chosen'
    shutil.copytree(model_dir, chosen)
    (result,) = node.set_parameters([Parameter('models', value=str(chosen))])
    assert result.successful
    assert node.get_parameter('models').value == str(chosen)
    values = harness.wait_status(lambda v: v['models_loaded'] == 'true')
    assert values['models_path'] == str(chosen)
    harness.tap(1, np.zeros(N_VALUES))
    ros.wait_for(lambda: harness.predictions)
    # A bad set later keeps the models in force.
    (result,) = node.set_parameters([Parameter('models', value=str(broken))])
    assert not result.successful and node.get_parameter('models').value == str(chosen)
    harness.tap(2, np.zeros(N_VALUES))
    ros.wait_for(lambda: len(harness.predictions) == 2)

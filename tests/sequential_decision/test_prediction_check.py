"""prediction_check's rules one by one, and the core's path for a refused prediction
(ROS-free: estimates are plain objects with the message's attribute names)."""

import math
from types import SimpleNamespace

import pytest
from sequential_decision.prediction_check import (
    MAX_COMPONENTS,
    REASONS,
    PredictionRefused,
    prediction_mixtures,
)
from test_decision_policies import Clock, runner, tap

N = MAX_COMPONENTS + 1


def estimate(name='position', unit='m', weights=(1.0,), means=(0.002,), sigmas=(0.0005,)):
    mixture = SimpleNamespace(weights=list(weights), means=list(means), sigmas=list(sigmas))
    return SimpleNamespace(
        name=name, unit=unit, mode=0.0, mean=0.0, std=0.0, entropy=0.0, mixture=mixture
    )


def test_a_whole_prediction_becomes_mixtures_in_the_paper_units():
    mixtures = prediction_mixtures(
        [
            estimate(weights=[0.6, 0.4], means=[0.002, -0.003], sigmas=[0.0005, 0.001]),
            estimate('orientation', 'rad', means=[math.pi / 2 + 0.1], sigmas=[0.02]),
        ],
        required=('position', 'orientation'),
    )
    assert mixtures['position'].means[0] == pytest.approx([2.0, -3.0])
    assert mixtures['position'].sigmas[0] == pytest.approx([0.5, 1.0])
    assert mixtures['orientation'].period == 180.0  # wrapped onto the label circle
    assert mixtures['orientation'].means[0][0] == pytest.approx(math.degrees(0.1) - 90.0)


@pytest.mark.parametrize(
    'estimates, reason',
    [
        ([], 'no_estimates'),
        ([estimate('stiffness')], 'unknown_quantity'),
        ([estimate(), estimate()], 'duplicate_quantity'),
        ([estimate(unit='mm')], 'wrong_unit'),
        ([estimate('curvature', 'lroc', means=[0.5], sigmas=[0.1])], 'missing_quantity'),
        ([estimate(means=[math.nan])], 'not_finite'),
        ([estimate(sigmas=[-math.inf])], 'not_finite'),
        ([estimate(weights=[0.5, 0.5])], 'mismatched_mixture'),
        ([estimate(weights=[], means=[], sigmas=[])], 'empty_mixture'),
        ([estimate(weights=[1.0] * N, means=[0.0] * N, sigmas=[1e-3] * N)], 'oversized_mixture'),
        ([estimate(weights=[-0.5])], 'bad_weight'),
        ([estimate(weights=[0.0])], 'bad_weight'),
        ([estimate(sigmas=[0.0])], 'bad_sigma'),
        ([estimate(means=[1e6])], 'out_of_range'),
        ([estimate(sigmas=[2.0])], 'out_of_range'),
    ],
)
def test_each_rule_refuses_with_its_reason(estimates, reason):
    with pytest.raises(PredictionRefused) as refused:
        prediction_mixtures(estimates, required=('position',))
    assert refused.value.reason == reason and reason in REASONS


def test_a_summary_that_is_not_finite_is_refused():
    broken = estimate()
    broken.entropy = math.nan
    with pytest.raises(PredictionRefused, match='not finite') as refused:
        prediction_mixtures([broken])
    assert refused.value.reason == 'not_finite'


def test_a_refused_prediction_for_the_tap_in_flight_is_a_failed_attempt():
    clock = Clock()
    r = runner(clock=clock)
    r.begin()
    assert r.on_prediction_refused(4, 'prediction for tap 4 refused') == []  # id not known
    r.on_tap_id(5)
    assert r.on_prediction_refused(4, 'another tap') == [] and not r.failures
    assert r.on_prediction_refused(5, 'prediction for tap 5 refused (bad_sigma)') == []
    assert r.state == 'waiting_retry' and 'bad_sigma' in r.failures[-1]
    clock.now += 0.6
    [retry] = r.poll()
    assert retry.attempt == 1 and retry.pose == r.start
    r.on_tap_id(6)
    r.on_prediction(6, tap(4.0, 20.0).mixtures)
    assert r.done and r.outcome.accepted and r.outcome.tap_ids == [6]

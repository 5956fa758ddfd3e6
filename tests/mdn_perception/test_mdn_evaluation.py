"""The experiment's scores on synthetic data with known answers."""

import numpy as np
import pytest
from mdn_perception.mixture import Mixture

from mdn_perception import evaluation as ev


def test_rms_and_per_group_rms():
    assert ev.rms([3.0, 4.0]) == pytest.approx(np.sqrt(12.5))
    assert np.isnan(ev.rms([]))
    by_stimulus = ev.rms_by_group([1.0, -1.0, 2.0, 6.0], [2, 2, 1, 1])
    assert list(by_stimulus) == [1, 2]
    assert by_stimulus[1] == pytest.approx(np.sqrt(20.0)) and by_stimulus[2] == 1.0


def test_bad_shapes_are_refused():
    with pytest.raises(ValueError, match='differ in length'):
        ev.rejection_curve([1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match='one-dimensional'):
        ev.rms(np.zeros((2, 2)))
    with pytest.raises(ValueError, match='non-finite'):
        ev.rejection_curve([1.0, 2.0], [0.0, np.nan])


def test_rejection_curve_known_answer():
    error = np.array([10.0, 1.0, 1.0])
    uncertainty = np.array([2.0, 0.0, 1.0])
    curve = ev.rejection_curve(error, uncertainty, thresholds=[-1.0, 0.0, 1.0, 2.0])
    assert np.isnan(curve.rms[0]) and curve.rejection[0] == 1.0
    np.testing.assert_allclose(curve.rms[1:], [1.0, 1.0, np.sqrt(102.0 / 3.0)])
    np.testing.assert_allclose(curve.rejection, [1.0, 2 / 3, 1 / 3, 0.0])
    default = ev.rejection_curve(error, uncertainty, n_thresholds=5)
    np.testing.assert_allclose(default.thresholds, [0.0, 0.5, 1.0, 1.5, 2.0])
    assert set(default.as_dict()) == {'thresholds', 'rms', 'rejection'}


def test_rms_after_rejecting_the_most_uncertain():
    rng = np.random.default_rng(0)
    error = np.concatenate([rng.normal(0, 1, 600), rng.normal(0, 10, 400)])
    uncertainty = np.concatenate([rng.uniform(0, 1, 600), rng.uniform(2, 3, 400)])
    assert ev.rms_after_rejecting(error, uncertainty, 0.4) == pytest.approx(ev.rms(error[:600]))
    assert ev.rms_after_rejecting(error, uncertainty, 0.0) == pytest.approx(ev.rms(error))
    with pytest.raises(ValueError):
        ev.rms_after_rejecting(error, uncertainty, 1.0)


def test_rejection_for_target_takes_the_least_rejection_and_respects_ties():
    error = np.array([10.0, 1.0, 1.0])
    uncertainty = np.array([2.0, 0.0, 1.0])
    found = ev.rejection_for_target(error, uncertainty, target=1.0)
    assert found.reached and found.rejection == pytest.approx(1 / 3)
    assert found.threshold == 1.0 and found.rms == 1.0
    # the two taps of uncertainty 1 go together: one of them alone cannot be accepted
    tied = ev.rejection_for_target([0.0, 0.0, 5.0], [0.0, 1.0, 1.0], target=1.0)
    assert tied.rejection == pytest.approx(2 / 3) and tied.threshold == 0.0
    missed = ev.rejection_for_target([5.0, 5.0], [0.0, 1.0], target=1.0)
    assert not missed.reached and np.isnan(missed.rejection)
    assert ev.rejection_for_target([0.5, 0.5], [0.0, 1.0], target=1.0).rejection == 0.0


def test_roc_auc_known_answers_and_sklearn_agreement():
    from sklearn.metrics import roc_auc_score

    assert ev.roc_auc([0.1, 0.2, 0.8, 0.9], [False, False, True, True]) == 1.0
    assert ev.roc_auc([0.9, 0.8, 0.2, 0.1], [False, False, True, True]) == 0.0
    assert ev.roc_auc([1.0, 1.0, 1.0], [True, False, False]) == 0.5
    # one positive above one negative, tied with the other: (1 + 0.5) / 2
    assert ev.roc_auc([1.0, 1.0, 0.0], [True, False, False]) == 0.75
    rng = np.random.default_rng(1)
    labels = rng.random(500) < 0.3
    scores = np.round(rng.normal(labels * 1.0, 1.0), 1)  # rounded: many ties
    assert ev.roc_auc(scores, labels) == pytest.approx(roc_auc_score(labels, scores))
    with pytest.raises(ValueError, match='both classes'):
        ev.roc_auc([1.0, 2.0], [True, True])


def _gaussian(mean, sigma, n, period=None):
    return Mixture(np.ones((n, 1)), np.full((n, 1), mean), np.full((n, 1), sigma), period=period)


def test_scores_of_a_calibrated_gaussian():
    rng = np.random.default_rng(2)
    sigma = 2.0
    truth = rng.normal(0.0, sigma, 20000)
    scores = ev.score_mixture(_gaussian(0.0, sigma, truth.size), truth)
    assert scores['rms_mode'] == pytest.approx(sigma, rel=0.02)
    assert scores['rms_mean'] == scores['rms_mode']
    assert scores['coverage_50'] == pytest.approx(0.5, abs=0.01)
    assert scores['coverage_90'] == pytest.approx(0.9, abs=0.01)
    # the mean NLL of a calibrated Gaussian is its entropy, 0.5 log(2 pi e sigma^2)
    assert scores['nll'] == pytest.approx(0.5 * np.log(2 * np.pi * np.e * sigma**2), abs=0.02)
    assert 'rms_mode_wrap' not in scores


def test_overconfident_intervals_cover_too_little():
    rng = np.random.default_rng(3)
    truth = rng.normal(0.0, 2.0, 20000)
    scores = ev.score_mixture(_gaussian(0.0, 1.0, truth.size), truth)
    # P(|Z| < 1.645 / 2) for a standard normal Z
    assert scores['coverage_90'] == pytest.approx(0.589, abs=0.01)


def test_orientation_rms_linear_and_wrap_aware():
    truth = np.array([-89.0, 89.0, -10.0])
    linear = Mixture(np.ones((3, 1)), np.array([[89.0], [-89.0], [10.0]]), np.ones((3, 1)))
    scores = ev.score_mixture(linear, truth, wrap_period=180.0)
    assert scores['rms_mode'] == pytest.approx(np.sqrt((178**2 * 2 + 20**2) / 3))
    assert scores['rms_mode_wrap'] == pytest.approx(np.sqrt((4 + 4 + 400) / 3))
    wrapped = Mixture(linear.weights, linear.means, linear.sigmas, period=180.0)
    assert ev.score_mixture(wrapped, truth)['rms_mode'] == pytest.approx(scores['rms_mode_wrap'])


def test_a_mixture_of_another_length_is_refused():
    with pytest.raises(ValueError, match='differ in length'):
        ev.score_mixture(_gaussian(0.0, 1.0, 3), np.zeros(4))

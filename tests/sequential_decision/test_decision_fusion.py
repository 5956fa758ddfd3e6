"""Fusion of an episode's taps in the episode frame (ROS-free)."""

import numpy as np
import pytest
from mdn_perception.mixture import Mixture
from sequential_decision.fusion import EpisodeFusion, QuantityPosterior, shift_mixture


def gaussian(mean, sigma, period=None):
    return Mixture([[1.0]], [[mean]], [[sigma]], period=period)


def bimodal(a, b, sigma=0.5):
    return Mixture([[0.5, 0.5]], [[a, b]], [[sigma, sigma]])


def test_two_taps_of_a_bimodal_position_fuse_to_the_right_mode():
    # The start is 4 mm from the crest; each tap alone cannot tell which side.
    truth = 4.0
    posterior = QuantityPosterior('position')
    posterior.add(bimodal(-truth, truth), shift=0.0)
    after_one = posterior.estimate()
    assert after_one.std > 3.0  # both modes still there
    dx = 3.0  # the second tap, 3 mm further along x, sees +/-7 mm
    posterior.add(bimodal(-(truth + dx), truth + dx), shift=dx)
    fused = posterior.estimate()
    assert fused.mode == pytest.approx(truth, abs=0.1)
    assert fused.std < 0.5
    assert fused.entropy < after_one.entropy - 0.5


def test_a_known_move_shifts_the_estimate_back_to_the_episode_frame():
    posterior = QuantityPosterior('position')
    posterior.add(gaussian(10.0, 0.4), shift=6.0)  # label 10 mm after moving +6 mm
    estimate = posterior.estimate()
    assert estimate.mode == pytest.approx(4.0, abs=0.05)
    assert estimate.mean == pytest.approx(4.0, abs=0.05)
    assert estimate.std == pytest.approx(0.4, abs=0.02)
    # A Gaussian's differential entropy is 0.5 log(2 pi e s^2); Huber's is 0.5 less.
    assert estimate.entropy == pytest.approx(0.5 * np.log(2 * np.pi * np.e * 0.16), abs=0.02)
    shifted = shift_mixture(gaussian(10.0, 0.4), 6.0)
    assert shifted.mode()[0] == pytest.approx(4.0)


def test_orientation_period_a_rotation_across_the_wrap():
    # Start at 85 deg; after +10 deg the ridge reads as 95 = -85 deg (period 180).
    posterior = QuantityPosterior('orientation')
    posterior.add(gaussian(85.0, 2.0, period=180.0), shift=0.0)
    posterior.add(gaussian(-85.0, 2.0, period=180.0), shift=10.0)
    estimate = posterior.estimate()
    assert estimate.mode == pytest.approx(85.0, abs=0.3)
    assert estimate.std == pytest.approx(2.0 / np.sqrt(2), abs=0.1)


def test_orientation_taps_either_side_of_the_wrap_agree_at_90_deg():
    posterior = QuantityPosterior('orientation')
    posterior.add(gaussian(89.0, 3.0, period=180.0))
    posterior.add(gaussian(-89.0, 3.0, period=180.0))
    estimate = posterior.estimate()
    assert abs(abs(estimate.mode) - 90.0) < 0.3
    assert abs(abs(estimate.mean) - 90.0) < 0.3
    assert estimate.std < 3.0  # one narrow peak on the circle, not two far apart


def test_one_confidently_wrong_tap_does_not_erase_the_truth():
    posterior = QuantityPosterior('position')
    for _ in range(3):
        posterior.add(gaussian(2.0, 0.3))
    posterior.add(gaussian(-12.0, 0.2))  # an outlier far away
    assert posterior.estimate().mode == pytest.approx(2.0, abs=0.1)


def test_curvature_does_not_move_and_missing_quantities_are_skipped():
    fusion = EpisodeFusion()
    fusion.add_tap({'curvature': gaussian(1.2, 0.2), 'position': gaussian(0.0, 1.0)}, 5.0, 30.0)
    estimates = fusion.estimates()
    assert set(estimates) == {'curvature', 'position'}
    assert estimates['curvature'].mode == pytest.approx(1.2, abs=0.01)
    assert estimates['position'].mode == pytest.approx(-5.0, abs=0.1)


def test_bad_input_is_refused():
    posterior = QuantityPosterior('orientation')
    with pytest.raises(ValueError, match='period'):
        posterior.add(gaussian(0.0, 1.0))  # a linear mixture for a circular quantity
    with pytest.raises(ValueError, match='no tap'):
        posterior.estimate()
    with pytest.raises(ValueError, match='unknown quantity'):
        QuantityPosterior('colour')


def test_the_full_posterior_mixture_reproduces_the_grid_density():
    # A bimodal position, an orientation across the wrap, a broad curvature.
    cases = {
        'position': [(bimodal(-6.0, 5.0, sigma=0.8), 0.0), (gaussian(2.0, 6.0), 0.0)],
        'orientation': [(Mixture([[0.6, 0.4]], [[88.0, -40.0]], [[3.0, 8.0]], period=180.0), 0)],
        'curvature': [(Mixture([[0.3, 0.7]], [[0.4, 2.1]], [[0.3, 0.1]]), 0.0)],
    }
    for name, taps in cases.items():
        posterior = QuantityPosterior(name)
        for mixture, shift in taps:
            posterior.add(mixture, shift)
        estimate = posterior.estimate()
        p = posterior.probabilities()
        fitted = estimate.mixture.pdf(posterior.points)[0] * posterior.grid.step
        assert 2 <= estimate.mixture.n_components <= 16
        assert np.abs(fitted - p).sum() < 0.05, name  # total variation below 2.5 %
        # The summaries stay the grid posterior's own.
        assert estimate.mode == pytest.approx(posterior.points[np.argmax(p)])
    one = QuantityPosterior('position')
    one.add(gaussian(3.0, 0.5))
    summary = one.estimate(full=False).mixture
    assert summary.n_components == 1 and summary.means[0, 0] == pytest.approx(3.0, abs=0.05)

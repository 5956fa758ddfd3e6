"""Mixture maths against closed forms and Monte Carlo."""

import numpy as np
import pytest
from mdn_perception.mixture import Mixture, difference, wrap
from scipy import integrate, stats


def bimodal():
    """Row 0: two well separated peaks; row 1: one broad and one narrow overlapping component."""
    return Mixture(
        weights=[[0.3, 0.7], [0.6, 0.4]],
        means=[[-5.0, 4.0], [0.0, 1.0]],
        sigmas=[[1.0, 0.5], [3.0, 0.2]],
    )


def test_shapes_indexing_and_normalised_weights():
    mix = Mixture([[2.0, 2.0], [1.0, 3.0]], [[0, 1], [2, 3]], [[1, 1], [1, 1]])
    np.testing.assert_allclose(mix.weights.sum(axis=1), 1.0)
    assert len(mix) == 2 and mix.n_components == 2
    one = mix[1]
    assert isinstance(one, Mixture) and len(one) == 1
    np.testing.assert_allclose(one.weights, [[0.25, 0.75]])
    for summary in (mix.mean(), mix.std(), mix.mode(), mix.entropy(), mix.cdf([0, 0])):
        assert summary.shape == (2,)
    assert mix.pdf(np.linspace(-1, 1, 7)).shape == (2, 7)
    assert len(Mixture.concatenate([mix, one])) == 3


@pytest.mark.parametrize(
    'weights, means, sigmas, why',
    [
        ([[0.5, 0.5]], [[0, 1]], [[1, 0]], 'sigmas'),
        ([[0.5, -0.5]], [[0, 1]], [[1, 1]], 'weights'),
        ([[0.5, 0.5]], [[0, np.nan]], [[1, 1]], 'means'),
        ([[0.5, 0.5]], [[0, 1, 2]], [[1, 1]], 'shape'),
    ],
)
def test_invalid_parameters_are_refused(weights, means, sigmas, why):
    with pytest.raises(ValueError, match=why):
        Mixture(weights, means, sigmas)


def test_single_gaussian_closed_forms():
    mix = Mixture([[1.0]], [[2.0]], [[0.5]])
    np.testing.assert_allclose(mix.mean(), [2.0])
    np.testing.assert_allclose(mix.std(), [0.5])
    np.testing.assert_allclose(mix.mode(), [2.0])
    np.testing.assert_allclose(mix.mode_numerical(), [2.0], atol=1e-9)
    # Huber's first-order approximation for one Gaussian: -log N(mu; mu, s^2) = log(s sqrt(2 pi))
    np.testing.assert_allclose(mix.entropy(), [np.log(0.5 * np.sqrt(2 * np.pi))])
    lo, hi = mix.interval(0.9)
    np.testing.assert_allclose([lo[0], hi[0]], stats.norm.interval(0.9, 2.0, 0.5), atol=1e-9)
    np.testing.assert_allclose(mix.log_likelihood([2.7]), stats.norm.logpdf(2.7, 2.0, 0.5))
    np.testing.assert_allclose(mix.cdf([1.1]), stats.norm.cdf(1.1, 2.0, 0.5))


def test_mean_and_variance_match_the_paper_formulas_and_monte_carlo():
    mix = bimodal()
    w, m, s = mix.weights, mix.means, mix.sigmas
    mean = (w * m).sum(1)
    variance = (w * s**2).sum(1) + (w * (m - mean[:, None]) ** 2).sum(1)
    np.testing.assert_allclose(mix.mean(), mean)
    np.testing.assert_allclose(mix.variance(), variance)
    np.testing.assert_allclose(mix.std(), np.sqrt(variance))
    draws = mix.sample(np.random.default_rng(0), 400_000)
    np.testing.assert_allclose(draws.mean(1), mean, atol=0.02)
    np.testing.assert_allclose(draws.std(1), np.sqrt(variance), rtol=0.01)


def test_entropy_is_the_huber_sum_and_close_to_the_true_entropy_for_separated_peaks():
    mix = bimodal()
    expected = []
    for w, m, s in zip(mix.weights, mix.means, mix.sigmas, strict=True):
        inner = [
            sum(wj * stats.norm.pdf(mi, mj, sj) for wj, mj, sj in zip(w, m, s, strict=True))
            for mi in m
        ]
        expected.append(-sum(wi * np.log(v) for wi, v in zip(w, inner, strict=True)))
    np.testing.assert_allclose(mix.entropy(), expected)
    # For well separated components the approximation is the sum of component entropies
    # evaluated at their centres; Monte Carlo -E[log p(Y)] is the true entropy, about 0.5 nats
    # (half a nat per component, the Gaussian's exp(-1/2) factor at the mean) above it.
    row = mix[0]
    draws = row.sample(np.random.default_rng(1), 200_000)[0]
    true_entropy = -row.log_pdf(draws)[0].mean()
    assert abs(true_entropy - row.entropy()[0] - 0.5) < 0.02


def test_entropy_grows_with_ambiguity():
    sharp = Mixture([[1.0, 0.0]], [[0.0, 8.0]], [[0.5, 0.5]])
    split = Mixture([[0.5, 0.5]], [[0.0, 8.0]], [[0.5, 0.5]])
    np.testing.assert_allclose(split.entropy() - sharp.entropy(), [np.log(2)], atol=1e-6)


def test_two_closed_form_modes_and_the_numerical_mode():
    # Component 0 is the most probable (0.6) but broad; component 1 is tall and narrow.
    mix = Mixture([[0.6, 0.4]], [[-3.0, 5.0]], [[4.0, 0.3]])
    np.testing.assert_allclose(mix.mode(), [5.0])  # max alpha / sigma
    np.testing.assert_allclose(mix.mode_max_weight(), [-3.0])  # max alpha
    grid = np.linspace(-20, 20, 400_001)
    brute = grid[np.argmax(mix.pdf(grid)[0])]
    np.testing.assert_allclose(mix.mode_numerical(), [brute], atol=1e-4)
    # Overlapping components: the peak lies between the component means.
    both = bimodal()[1]
    grid = np.linspace(-10, 10, 200_001)
    np.testing.assert_allclose(
        both.mode_numerical(), [grid[np.argmax(both.pdf(grid)[0])]], atol=1e-4
    )


def test_pdf_integrates_to_one_and_cdf_is_its_integral():
    mix = bimodal()
    for row in range(len(mix)):
        area, _ = integrate.quad(lambda y, r=row: mix[r].pdf([y])[0, 0], -40, 40, limit=200)
        np.testing.assert_allclose(area, 1.0, atol=1e-7)
        part, _ = integrate.quad(lambda y, r=row: mix[r].pdf([y])[0, 0], -40, 0.5, limit=200)
        np.testing.assert_allclose(mix[row].cdf([0.5]), [part], atol=1e-7)


@pytest.mark.parametrize('level', [0.5, 0.9])
def test_central_intervals_hold_their_mass_by_monte_carlo(level):
    mix = bimodal()
    lo, hi = mix.interval(level)
    np.testing.assert_allclose(mix.cdf(lo), 0.5 * (1 - level), atol=1e-9)
    np.testing.assert_allclose(mix.cdf(hi), 0.5 * (1 + level), atol=1e-9)
    draws = mix.sample(np.random.default_rng(2), 200_000)
    inside = ((draws >= lo[:, None]) & (draws <= hi[:, None])).mean(axis=1)
    np.testing.assert_allclose(inside, level, atol=0.005)
    truths = draws[:, :1000]
    coverage = np.mean([mix.covers(truths[:, i], level) for i in range(1000)], axis=0)
    np.testing.assert_allclose(coverage, level, atol=0.04)


def test_log_likelihood_of_each_rows_truth():
    mix = bimodal()
    truth = np.array([3.5, -1.0])
    expected = [
        np.log(sum(w * stats.norm.pdf(t, m, s) for w, m, s in zip(*params, strict=True)))
        for t, params in zip(
            truth, zip(mix.weights, mix.means, mix.sigmas, strict=True), strict=True
        )
    ]
    np.testing.assert_allclose(mix.log_likelihood(truth), expected)
    # Far in a tail the log space keeps it finite where the density underflows.
    far = Mixture([[1.0]], [[0.0]], [[1e-3]])
    assert np.isfinite(far.log_likelihood([5.0])[0])


def test_scaling_to_si_units():
    mix = bimodal()
    metres = mix.scaled(1e-3)
    np.testing.assert_allclose(metres.mean(), mix.mean() * 1e-3)
    np.testing.assert_allclose(metres.std(), mix.std() * 1e-3)
    np.testing.assert_allclose(metres.entropy(), mix.entropy() + np.log(1e-3))


# -- wrap-aware (period) mixtures --------------------------------------------------------------


def test_wrap_and_difference():
    np.testing.assert_allclose(wrap([95.0, -95.0, 90.0, 10.0], 180.0), [-85.0, 85.0, -90.0, 10.0])
    np.testing.assert_allclose(difference(89.0, -89.0, 180.0), -2.0)
    np.testing.assert_allclose(difference(89.0, -89.0), 178.0)


def test_a_mode_near_the_seam_is_one_peak_on_the_circle():
    # Components at +88 and -88 deg sit 4 deg apart across the +-90 seam.
    circular = Mixture([[0.5, 0.5]], [[88.0, -88.0]], [[3.0, 3.0]], period=180.0)
    linear = Mixture([[0.5, 0.5]], [[88.0, -88.0]], [[3.0, 3.0]])
    assert abs(difference(circular.mean()[0], 90.0, 180.0)) < 1e-6
    assert abs(linear.mean()[0]) < 1e-9
    assert circular.std()[0] < 5.0 < linear.std()[0]
    assert circular.entropy()[0] < linear.entropy()[0]
    assert abs(difference(circular.mode_numerical()[0], 90.0, 180.0)) < 1e-4
    lo, hi = circular.interval(0.9)
    assert hi[0] - lo[0] < 20.0
    assert circular.covers([-89.0], 0.9)[0] and circular.covers([89.0], 0.9)[0]
    assert not circular.covers([0.0], 0.9)[0]


def test_circular_summaries_of_one_narrow_component_equal_the_linear_ones():
    circular = Mixture([[1.0]], [[20.0]], [[2.0]], period=180.0)
    linear = Mixture([[1.0]], [[20.0]], [[2.0]])
    np.testing.assert_allclose(circular.mean(), linear.mean(), atol=1e-9)
    np.testing.assert_allclose(circular.std(), linear.std(), rtol=1e-9)
    np.testing.assert_allclose(circular.entropy(), linear.entropy(), atol=1e-9)
    for level in (0.5, 0.9):
        np.testing.assert_allclose(circular.interval(level), linear.interval(level), atol=1e-6)
    np.testing.assert_allclose(circular.log_likelihood([21.0]), linear.log_likelihood([21.0]))


def test_circular_density_integrates_to_one_over_a_period_and_intervals_by_monte_carlo():
    mix = Mixture([[0.4, 0.6]], [[80.0, -60.0]], [[15.0, 25.0]], period=180.0)
    area, _ = integrate.quad(lambda y: mix.pdf([y])[0, 0], -90, 90, limit=200)
    np.testing.assert_allclose(area, 1.0, atol=1e-7)
    np.testing.assert_allclose(mix.cdf([90.0 - 1e-12]), [1.0], atol=1e-9)
    truths = mix.sample(np.random.default_rng(3), 20_000)[0]
    for level in (0.5, 0.9):
        lo, hi = mix.interval(level)
        inside = ((truths - lo[0]) % 180.0) <= hi[0] - lo[0]
        np.testing.assert_allclose(inside.mean(), level, atol=0.01)
    # Circular mean and std against their Monte Carlo definitions.
    angles = truths * 2 * np.pi / 180.0
    resultant = np.mean(np.exp(1j * angles))
    np.testing.assert_allclose(mix.mean()[0], np.angle(resultant) * 180 / (2 * np.pi), atol=0.5)
    circ_std = np.sqrt(-2 * np.log(abs(resultant))) * 180 / (2 * np.pi)
    np.testing.assert_allclose(mix.std()[0], circ_std, rtol=0.02)

"""Sigma calibration: the fitted factor, what it changes, and how a model carries it."""

import numpy as np
import pytest
from mdn_perception.calibration import SCALE_BOUNDS, fit_sigma_scale
from mdn_perception.mixture import Mixture
from mdn_perception.model_file import load_model, save_model
from mdn_perception.training import TrainConfig, train_model
from mdn_problems import ambiguous_problem


def _too_wide(n: int, factor: float, seed: int = 0):
    """Truths from a two-component mixture per row, predicted with sigmas ``factor`` too wide."""
    rng = np.random.default_rng(seed)
    means = np.column_stack([rng.uniform(-5, 0, n), rng.uniform(1, 6, n)])
    sigmas = rng.uniform(0.2, 0.8, (n, 2))
    weights = np.column_stack([np.full(n, 0.3), np.full(n, 0.7)])
    pick = (rng.random(n) < 0.7).astype(int)
    rows = np.arange(n)
    truth = means[rows, pick] + sigmas[rows, pick] * rng.standard_normal(n)
    return Mixture(weights, means, sigmas * factor), truth


@pytest.mark.parametrize('factor', [0.5, 1.0, 2.5])
def test_the_fitted_factor_undoes_a_known_widening(factor):
    mixture, truth = _too_wide(20_000, factor)
    assert fit_sigma_scale(mixture, truth) == pytest.approx(1.0 / factor, rel=0.03)


def test_calibration_brings_interval_coverage_to_its_level():
    mixture, truth = _too_wide(20_000, 2.0)
    assert np.mean(mixture.covers(truth, 0.9)) > 0.99  # far too wide before
    fitted = mixture.widened(fit_sigma_scale(mixture, truth))
    for level in (0.5, 0.9):
        assert np.mean(fitted.covers(truth, level)) == pytest.approx(level, abs=0.015)
    np.testing.assert_array_equal(fitted.means, mixture.means)  # modes and errors unchanged
    np.testing.assert_array_equal(fitted.weights, mixture.weights)
    assert np.all(fitted.entropy() < mixture.entropy())


def test_the_factor_stays_within_its_bounds_and_bad_truths_are_refused():
    mixture = Mixture(np.ones((3, 1)), np.zeros((3, 1)), np.full((3, 1), 1e-3))
    far = np.array([50.0, -50.0, 60.0])  # wants a factor beyond the upper bound
    assert fit_sigma_scale(mixture, far) == pytest.approx(SCALE_BOUNDS[1], rel=1e-3)
    with pytest.raises(ValueError, match='NaN'):
        fit_sigma_scale(mixture, [0.0, np.nan, 0.0])
    with pytest.raises(ValueError, match='one truth per mixture row'):
        fit_sigma_scale(mixture, [0.0, 0.0])
    with pytest.raises(ValueError, match='positive'):
        mixture.widened(0.0)


def test_training_calibrates_an_mdn_and_the_file_carries_the_factor(tmp_path):
    x, y = ambiguous_problem(n=600)
    # Heavy dropout leaves the evaluation-mode network's sigmas too wide: the fit narrows them.
    config = dict(kind='mdn', components=3, hidden_layers=1, units=32, epochs=60, patience=60)
    config.update(dropout=0.5, l2=0.1, batch_size=32, val_fraction=0.3, seed=1)
    calibrated, history = train_model(TrainConfig(**config), x, y, 'position', False)
    plain, plain_history = train_model(
        TrainConfig(**config, calibrate=False), x, y, 'position', False
    )
    assert plain.sigma_scale == 1.0 and 'sigma_scale' not in plain_history
    assert history['sigma_scale'] == calibrated.sigma_scale < 1.0
    held_out_x, held_out_y = ambiguous_problem(n=2000, seed=7)
    before = np.mean(plain.predict(held_out_x).log_likelihood(held_out_y))
    after = np.mean(calibrated.predict(held_out_x).log_likelihood(held_out_y))
    assert after > before  # the same weights: only the sigmas moved, and for the better
    np.testing.assert_array_equal(
        calibrated.predict(held_out_x[:5]).means, plain.predict(held_out_x[:5]).means
    )

    loaded = load_model(save_model(calibrated, tmp_path / 'p.pt'))
    assert loaded.sigma_scale == calibrated.sigma_scale
    np.testing.assert_allclose(
        loaded.predict(held_out_x[:5]).sigmas, calibrated.predict(held_out_x[:5]).sigmas, rtol=1e-6
    )


def test_a_state_without_a_factor_is_uncalibrated_and_a_bad_factor_is_refused(tiny_models):
    mdn = tiny_models['mdn']
    state = mdn.state()
    del state['sigma_scale']
    assert type(mdn).from_state(state).sigma_scale == 1.0
    with pytest.raises(ValueError, match='sigma_scale'):
        type(mdn).from_state({**state, 'sigma_scale': float('nan')})

"""Training: the MDN finds both answers of an ambiguous problem, the NN their mean."""

import numpy as np
import pytest
import torch
from mdn_perception.networks import mixture_nll
from mdn_perception.training import TrainConfig, train_model, validation_loss
from mdn_problems import ambiguous_problem

FAST = dict(hidden_layers=1, units=32, epochs=150, patience=15, l2=0.1, dropout=0.0, batch_size=32)


@pytest.fixture(scope='module')
def trained():
    x, y = ambiguous_problem()
    mdn, history = train_model(
        TrainConfig(kind='mdn', components=3, **FAST), x, y, 'position', False
    )
    nn_model, _ = train_model(TrainConfig(kind='nn', **FAST), x, y, 'position', False)
    return mdn, nn_model, history


def test_mdn_recovers_both_modes_and_the_nn_returns_their_mean(trained):
    mdn, nn_model, history = trained
    u = np.array([0.1, 0.5, 0.9])
    x = np.column_stack([u * 10.0 + 3.0, np.zeros((3, 3))]).astype(np.float32)
    mixture = mdn.predict(x)
    truth = 1.0 + 2.0 * u
    for row, peak in enumerate(truth):
        heavy = mixture.weights[row] > 0.15
        means = mixture.means[row][heavy]
        # One heavy component near each of +peak and -peak, each carrying about half the mass.
        assert np.min(np.abs(means - peak)) < 0.25, (peak, mixture.means[row])
        assert np.min(np.abs(means + peak)) < 0.25, (peak, mixture.means[row])
        positive = mixture.weights[row][mixture.means[row] > 0].sum()
        assert 0.3 < positive < 0.7
        assert abs(abs(mixture.mode()[row]) - peak) < 0.25
    assert np.all(np.abs(nn_model.predict(x).mean()) < 0.4)
    assert np.all(nn_model.predict(x).std() > 1.0)  # its sigma: the RMS residual, about 2
    assert history['stopped_early'] and history['epochs_run'] < 150
    assert history['best_epoch'] == int(np.argmin(history['val_loss']))


def test_mdn_is_far_more_likely_than_the_nn_on_held_out_data(trained):
    mdn, nn_model, _ = trained
    x, y = ambiguous_problem(n=400, seed=9)
    assert validation_loss(mdn, x, y) < -np.mean(nn_model.predict(x).log_likelihood(y)) - 0.5
    assert validation_loss(nn_model, x, y) == pytest.approx(
        np.mean((nn_model.predict(x).mean() - y) ** 2)
    )


def test_training_is_deterministic_under_a_seed():
    x, y = ambiguous_problem(n=300)
    config = TrainConfig(kind='mdn', hidden_layers=1, units=8, epochs=3, seed=5)
    first, h1 = train_model(config, x, y, 'position', progress=False)
    second, h2 = train_model(config, x, y, 'position', progress=False)
    assert h1['val_loss'] == h2['val_loss']
    np.testing.assert_array_equal(first.predict(x).means, second.predict(x).means)
    other, h3 = train_model(
        TrainConfig(**{**config.to_dict(), 'seed': 6}), x, y, 'position', False
    )
    assert h3['val_loss'] != h1['val_loss']


def test_model_takes_raw_pixels_and_returns_the_papers_units():
    # Inputs in the thousands and targets offset by 100: standardisation happens inside.
    x, y = ambiguous_problem(n=600)
    x = x * 1000.0 + 5000.0
    model, _ = train_model(TrainConfig(kind='nn', **FAST), x, np.abs(y) + 100.0, 'position', False)
    prediction = model.predict(x).mean()
    assert np.sqrt(np.mean((prediction - (np.abs(y) + 100.0)) ** 2)) < 0.3


def test_wrap_mode_learns_across_the_seam():
    # Orientation near +-90 deg: linear targets would split into two far-apart clusters.
    rng = np.random.default_rng(1)
    n = 800
    angle = rng.uniform(-30.0, 30.0, n)  # deg from the seam
    truth = (angle + 90.0 + 90.0) % 180.0 - 90.0
    x = np.column_stack([angle, rng.normal(size=n)]).astype(np.float32)
    config = TrainConfig(kind='mdn', components=2, orientation_mode='wrap', **FAST)
    model, _ = train_model(config, x, truth, 'orientation', progress=False)
    mixture = model.predict(x)
    assert mixture.period == 180.0
    error = (mixture.mode_numerical() - truth + 90.0) % 180.0 - 90.0
    assert np.sqrt(np.mean(error**2)) < 3.0
    linear_config = TrainConfig(**{**config.to_dict(), 'orientation_mode': 'linear', 'epochs': 1})
    linear, _ = train_model(linear_config, x, truth, 'orientation', progress=False)
    assert linear.predict(x).period is None


def test_nll_is_computed_in_log_space():
    # A far-off target with a tiny sigma: the density underflows, the log-likelihood does not.
    log_weights = torch.log(torch.tensor([[0.5, 0.5]]))
    means = torch.tensor([[0.0, 1.0]])
    sigmas = torch.tensor([[1e-3, 1e-3]])
    loss = mixture_nll(log_weights, means, sigmas, torch.tensor([0.5]))
    assert torch.isfinite(loss)
    expected = -np.log(0.5) + np.log(1e-3 * np.sqrt(2 * np.pi)) + 0.5 * (0.5 / 1e-3) ** 2
    assert float(loss) == pytest.approx(expected, rel=1e-5)


def test_bad_configuration_and_data_are_refused():
    with pytest.raises(ValueError, match='dropout'):
        TrainConfig(dropout=1.5)
    with pytest.raises(ValueError, match='unknown field'):
        TrainConfig.from_dict({'layers': 3})
    x, y = ambiguous_problem(n=50)
    y[3] = np.nan
    with pytest.raises(ValueError, match='NaN'):
        train_model(TrainConfig(epochs=1), x, y, 'position', progress=False)


@pytest.mark.parametrize('kind, mode', [('mdn', 'linear'), ('mdn', 'wrap'), ('nn', 'linear')])
def test_folded_small_batch_path_equals_torch(kind, mode):
    from mdn_perception.neural import SMALL_BATCH

    x, y = ambiguous_problem(n=400, inputs=5)
    x = x * 30.0 - 7.0  # raw-pixel-like offsets and scales: standardisation is folded in too
    config = TrainConfig(kind=kind, orientation_mode=mode, hidden_layers=2, units=16, epochs=3)
    model, _ = train_model(config, x, y * 20.0, 'orientation', progress=False)
    big = model.predict(x[: SMALL_BATCH + 8])  # torch
    for rows in (slice(0, 1), slice(3, 3 + SMALL_BATCH)):
        small = model.predict(x[rows])  # folded numpy
        np.testing.assert_allclose(small.weights, big.weights[rows], rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose(small.means, big.means[rows], rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(small.sigmas, big.sigmas[rows], rtol=1e-4, atol=1e-6)

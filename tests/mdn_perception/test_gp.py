"""The sparse GP core: SoR's equations, the inner fit, standardisation and its state."""

import math

import numpy as np
import pytest
import torch
from mdn_perception.gp import KERNELS, GPConfig, GPError, SparseGP, make_kernel, train_gp
from mdn_perception.model_file import load_model, save_model

torch.set_num_threads(1)


def _smooth_data(n=120, seed=0, noise=0.05):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-3.0, 3.0, size=(n, 1))
    y = np.sin(2.0 * x[:, 0]) + noise * rng.normal(size=n)
    return x, y


@pytest.mark.parametrize('kernel', KERNELS)
def test_recovers_a_smooth_function(kernel):
    x, y = _smooth_data()
    gp = SparseGP.fit(GPConfig(kernel=kernel, lengthscale=0.5, inducing_points=40), x, y)
    grid = np.linspace(-2.8, 2.8, 50).reshape(-1, 1)
    mean, std = gp.predict(grid)
    truth = np.sin(2.0 * grid[:, 0])
    assert np.sqrt(np.mean((mean - truth) ** 2)) < 0.1
    # the predictive std includes the fitted noise (0.05 here) and is finite and positive
    assert np.all(std > 0.03) and np.all(std < 0.3)
    assert 0.02 < math.sqrt(gp.noise_variance) * gp.y_std < 0.1


def test_raw_units_go_in_and_come_out():
    x, y = _smooth_data()
    scaled = SparseGP.fit(GPConfig(lengthscale=0.5, inducing_points=40), x * 50 + 7, y * 30 + 4)
    plain = SparseGP.fit(GPConfig(lengthscale=0.5, inducing_points=40), x, y)
    grid = np.linspace(-2.0, 2.0, 9).reshape(-1, 1)
    mean_scaled, std_scaled = scaled.predict(grid * 50 + 7)
    mean_plain, std_plain = plain.predict(grid)
    np.testing.assert_allclose(mean_scaled, mean_plain * 30 + 4, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(std_scaled, std_plain * 30, rtol=1e-6)


def _dense_sor(gp, x, y, x_test):
    """SoR by the textbook's dense n x n equations, in the model's standardised space."""
    to_s = lambda a: (torch.from_numpy(a) - gp._x_mean) / gp._x_std  # noqa: E731
    xs, ts = to_s(x), to_s(x_test)
    ys = (torch.from_numpy(y) - gp.y_mean) / gp.y_std
    kernel = make_kernel(gp.config.kernel, gp.config.lengthscale, gp.config.rq_alpha)
    s2, n2 = gp.signal_variance, gp.noise_variance
    z = gp._inducing
    k_uu = s2 * (kernel(z, z).to_dense() + gp.jitter * torch.eye(len(z), dtype=torch.float64))
    k_uf = s2 * kernel(z, xs).to_dense()
    k_su = s2 * kernel(ts, z).to_dense()
    q_ff = k_uf.T @ torch.linalg.solve(k_uu, k_uf)
    cov = q_ff + n2 * torch.eye(len(xs), dtype=torch.float64)
    lml = torch.distributions.MultivariateNormal(torch.zeros(len(xs)), cov).log_prob(ys)
    sigma = torch.linalg.inv(k_uf @ k_uf.T + n2 * k_uu)
    mean = k_su @ sigma @ k_uf @ ys
    var = n2 * ((k_su @ sigma) * k_su).sum(1) + n2
    return float(lml), mean.detach().numpy(), var.sqrt().detach().numpy(), q_ff, ys


@pytest.mark.parametrize('kernel', KERNELS)
def test_matches_dense_subset_of_regressors_and_maximises_its_likelihood(kernel):
    rng = np.random.default_rng(1)
    x = rng.uniform(-3.0, 3.0, size=(150, 3))
    y = np.sin(x[:, 0]) + 0.5 * x[:, 1] + 0.1 * rng.normal(size=150)
    x_test = rng.uniform(-3.0, 3.0, size=(20, 3))
    gp = SparseGP.fit(GPConfig(kernel=kernel, lengthscale=1.5, inducing_points=25), x, y)
    lml, mean, std, q_ff, ys = _dense_sor(gp, x, y, x_test)
    assert gp.log_marginal_likelihood == pytest.approx(lml, abs=1e-6 * abs(lml) + 1e-6)
    pred_mean, pred_std = gp.predict(x_test)
    np.testing.assert_allclose(pred_mean, mean * gp.y_std + gp.y_mean, atol=1e-6)
    np.testing.assert_allclose(pred_std, std * gp.y_std, rtol=1e-6)
    # the inner loop found the optimum of signal and noise levels
    eye = torch.eye(len(ys), dtype=torch.float64)
    for fs, fn in ((0.8, 1.0), (1.25, 1.0), (1.0, 0.8), (1.0, 1.25)):
        cov = fs * q_ff + fn * gp.noise_variance * eye
        other = torch.distributions.MultivariateNormal(torch.zeros(len(ys)), cov).log_prob(ys)
        assert float(other) < lml


def test_inducing_points_are_capped_by_the_data_and_seeded():
    x, y = _smooth_data(n=30)
    gp = SparseGP.fit(GPConfig(lengthscale=0.5, inducing_points=500), x, y)
    assert gp.inducing_points == 30
    a = SparseGP.fit(GPConfig(lengthscale=0.5, inducing_points=10, seed=3), x, y)
    b = SparseGP.fit(GPConfig(lengthscale=0.5, inducing_points=10, seed=3), x, y)
    c = SparseGP.fit(GPConfig(lengthscale=0.5, inducing_points=10, seed=4), x, y)
    assert torch.equal(a._inducing, b._inducing)
    assert not torch.equal(a._inducing, c._inducing)


def test_state_round_trip_through_weights_only_load(tmp_path):
    x, y = _smooth_data()
    gp = SparseGP.fit(GPConfig(kernel='matern32', lengthscale=0.7, inducing_points=30), x, y)
    path = tmp_path / 'gp.pt'
    torch.save(gp.state(), path)
    loaded = SparseGP.from_state(torch.load(path, weights_only=True))
    grid = np.linspace(-3, 3, 17).reshape(-1, 1)
    for got, want in zip(loaded.predict(grid), gp.predict(grid), strict=True):
        np.testing.assert_array_equal(got, want)
    assert loaded.config == gp.config


def test_bad_state_is_refused_with_a_reason():
    x, y = _smooth_data()
    state = SparseGP.fit(GPConfig(lengthscale=0.5, inducing_points=20), x, y).state()
    with pytest.raises(GPError, match='version'):
        SparseGP.from_state({**state, 'gp_state_version': 99})
    with pytest.raises(GPError, match='incomplete'):
        SparseGP.from_state({k: v for k, v in state.items() if k != 'weights'})
    with pytest.raises(GPError, match='var_root has shape'):
        SparseGP.from_state({**state, 'var_root': state['var_root'][:5]})


def test_bad_config_and_inputs_are_refused():
    with pytest.raises(GPError, match='unknown kernel'):
        GPConfig(kernel='cosine')
    with pytest.raises(GPError, match='lengthscale'):
        GPConfig(lengthscale=float('nan'))
    with pytest.raises(GPError, match='inducing_points'):
        GPConfig(inducing_points=0)
    x, y = _smooth_data()
    with pytest.raises(GPError, match='targets'):
        SparseGP.fit(GPConfig(), x, y[:-1])
    bad = y.copy()
    bad[3] = np.nan
    with pytest.raises(GPError, match='NaN'):
        SparseGP.fit(GPConfig(), x, bad)
    gp = SparseGP.fit(GPConfig(lengthscale=0.5, inducing_points=20), x, y)
    with pytest.raises(GPError, match='columns'):
        gp.predict(np.zeros((2, 3)))
    with pytest.raises(GPError, match='NaN or inf'):
        gp.predict(np.array([[np.inf]]))


def test_gp_kind_predicts_a_one_component_mixture_and_round_trips_its_model_file(tmp_path):
    rng = np.random.default_rng(2)
    x = rng.normal(size=(80, 254)).astype(np.float32)
    y = 3.0 * x[:, 0] - x[:, 5] + 0.1 * rng.normal(size=80)
    config = GPConfig(kernel='matern52', lengthscale=20.0, inducing_points=30)
    model, history = train_gp(config, x, y, 'position', progress=False)
    assert history['inducing_points'] == 30 and history['seconds'] > 0
    mixture = model.predict(x[:7])
    assert mixture.weights.shape == (7, 1) and np.all(mixture.weights == 1.0)
    mean, std = model.gp.predict(x[:7])
    np.testing.assert_allclose(mixture.means[:, 0], mean)
    np.testing.assert_allclose(mixture.sigmas[:, 0], std)
    assert np.all(std >= math.sqrt(model.gp.noise_variance) * model.gp.y_std * (1 - 1e-9))
    path = tmp_path / 'gp.model'
    save_model(model, path)
    loaded = load_model(path, quantity='position', input_length=254)
    assert loaded.kind == 'gp' and loaded.unit == 'mm' and loaded.config['kernel'] == 'matern52'
    np.testing.assert_array_equal(loaded.predict(x[:7]).means, mixture.means)
    with pytest.raises(ValueError, match='254'):
        loaded.predict(x[:2, :10])

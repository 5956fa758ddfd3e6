"""The one-tap kernel: torch's numbers, the general path's, its refusals, through the node."""

import numpy as np
import pytest
import torch
from isolation import domain
from mdn_perception.data import QUANTITIES
from mdn_perception.mixture import Mixture
from mdn_perception.model_file import save_model
from mdn_perception.neural import mdn_components
from mdn_perception.predictor_core import PredictorCore, TapHandler, to_si
from mdn_perception.tap_kernel import SUMMARIES, TapKernel, takes
from mdn_perception.training import TrainConfig, train_model
from predictor_support import BROKEN_OUTPUTS, N_VALUES, Harness, broken

K = 3


@pytest.fixture(scope='module')
def linear():
    """Three linear MDNs of other depths and widths (1-3 layers, 6-12 units), K = 3, the
    position one calibrated (sigma_scale 1.3); with their training inputs under 'x'."""
    x = np.random.default_rng(3).normal(size=(200, N_VALUES)).astype(np.float32)
    models = {'x': x}
    for quantity, layers, units, y in (
        ('position', 2, 8, x[:, 0] * 5.0),
        ('orientation', 1, 12, x[:, 1] * 40.0),
        ('curvature', 3, 6, x[:, 2] * 0.1 + 0.5),
    ):
        config = TrainConfig(hidden_layers=layers, units=units, epochs=2, components=K)
        models[quantity], _ = train_model(config, x, y, quantity, progress=False)
    models['position'].sigma_scale = 1.3
    return models


def three(models):
    return [models[q] for q in ('position', 'orientation', 'curvature')]


def torch_estimate(model, x):
    """The SI Estimate of one tap from the torch network itself (eval mode) and Mixture."""
    with torch.inference_mode():
        outputs = model.network(model.standardise_x(torch.from_numpy(x[None, :])))
    arrays = tuple(t.double().numpy() for t in outputs)
    components = mdn_components(arrays, model.norm.y_scale, model.norm.y_center, model.sigma_scale)
    (estimate,) = to_si(Mixture(*components), model.quantity)
    return estimate


def test_the_kernel_equals_torch_within_1e_5(linear):
    """Weights to 1e-5, means, modes, means and stds to 1e-5 target stds, sigmas to 1e-5
    relative, entropies to 1e-5 nats: float32 networks, float64 summaries."""
    models = three(linear)
    kernel = TapKernel(models)
    assert takes(models) and kernel.names == ['position', 'orientation', 'curvature']
    for row in range(0, 200, 20):
        x = linear['x'][row]
        block = kernel(x)
        for i, model in enumerate(models):
            reference = torch_estimate(model, x)
            unit = model.norm.y_scale * QUANTITIES[model.quantity].si_scale
            weights, means, sigmas = (block[i, j * K : (j + 1) * K] for j in range(3))
            np.testing.assert_allclose(weights, reference.weights, atol=1e-5)
            np.testing.assert_allclose(means, reference.means, atol=1e-5 * unit)
            np.testing.assert_allclose(sigmas, reference.sigmas, rtol=1e-5)
            summary = dict(zip(SUMMARIES, block[i, 3 * K :], strict=True))
            for name in ('mode', 'mean', 'std'):
                assert summary[name] == pytest.approx(getattr(reference, name), abs=1e-5 * unit)
            assert summary['entropy'] == pytest.approx(reference.entropy, abs=1e-5)


def test_one_tap_equals_the_general_path_and_keeps_its_numbers(linear):
    core = PredictorCore(three(linear))
    x = linear['x']
    batch = core.estimates(x[:6])  # several taps: stacked pass and Mixture
    first = core.estimates(x[0])[0]  # one tap: the kernel
    kept = [(e.mode, e.entropy, e.weights.copy(), e.sigmas.copy()) for e in first]
    for row in range(6):
        for one, general in zip(core.estimates(x[row])[0], batch[row], strict=True):
            assert (one.name, one.unit) == (general.name, general.unit)
            for field in SUMMARIES:
                assert getattr(one, field) == pytest.approx(
                    getattr(general, field), rel=1e-5, abs=1e-7
                )
            for field in ('weights', 'means', 'sigmas'):
                np.testing.assert_allclose(
                    getattr(one, field), getattr(general, field), rtol=1e-5, atol=1e-7
                )
    for estimate, (mode, entropy, weights, sigmas) in zip(first, kept, strict=True):
        assert (estimate.mode, estimate.entropy) == (mode, entropy)  # not overwritten
        np.testing.assert_array_equal(estimate.weights, weights)
        np.testing.assert_array_equal(estimate.sigmas, sigmas)


def test_the_kernel_takes_linear_mdns_that_share_k_only(linear, tiny_models):
    assert takes(three(linear)) and not takes([])
    assert not takes([tiny_models['nn']])  # a regressor
    x = linear['x']

    def tiny(quantity, **config):
        config = TrainConfig(hidden_layers=1, units=4, epochs=1, **config)
        return train_model(config, x, x[:, 1] * 40.0, quantity, progress=False)[0]

    wrapped = tiny('orientation', components=K, orientation_mode='wrap')
    assert wrapped.period is not None and not takes([linear['position'], wrapped])
    other_k = tiny('curvature', components=2)
    assert not takes([linear['position'], other_k])
    with pytest.raises(ValueError, match='linear target'):
        TapKernel([linear['position'], other_k])


def test_refusals_after_the_kernel_keep_their_reasons(linear):
    """A non-finite or absurd answer from the kernel goes to the general path, which names it;
    TapHandler counts it."""
    x = linear['x'][0]
    others = [linear['orientation'], linear['curvature']]
    for head, value, expected in BROKEN_OUTPUTS:
        core = PredictorCore([broken(linear['position'], head, value), *others])
        assert takes(list(core.models.values()))
        handler = TapHandler(core)
        outcome = handler.handle(1, x)
        assert outcome.estimates is None and 'tap 1 rejected' in outcome.log
        assert handler.health.rejected == {expected: 1}, (head, value)
        good = handler.handle(2, linear['x'][1])
        assert good.estimates is None  # the broken head answers nothing for any tap
    handler = TapHandler(PredictorCore(three(linear)))
    assert len(handler.handle(1, x).estimates) == 3
    assert handler.handle(2, np.full(N_VALUES, np.nan, np.float32)).estimates is None
    assert handler.health.snapshot()['rejected.not_finite'] == '1'


def test_the_node_publishes_the_kernels_answers_tap_after_tap(ros, linear, tmp_path, monkeypatch):
    """Through the node (one TactilePrediction refilled per tap): each tap's own numbers, and
    the timing figures on ~/status."""
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain(47)))
    for model in three(linear):
        save_model(model, tmp_path / f'{model.quantity}.pt')
    harness = Harness(ros, models=str(tmp_path))
    core = PredictorCore.from_paths(str(tmp_path))
    x = linear['x']
    for tap_id in (1, 2, 3):
        harness.tap(tap_id, x[tap_id])
    ros.wait_for(lambda: len(harness.predictions) == 3)
    values = harness.wait_status(lambda v: v.get('accepted.taps') == '3')
    assert [p.tap_id for p in harness.predictions] == [1, 2, 3]
    for prediction in harness.predictions:
        expected = core.estimates(x[prediction.tap_id])[0]
        for message, estimate in zip(prediction.estimates, expected, strict=True):
            assert (message.name, message.unit) == (estimate.name, estimate.unit)
            for field in SUMMARIES:
                assert getattr(message, field) == pytest.approx(getattr(estimate, field), 1e-12)
            for field in ('weights', 'means', 'sigmas'):
                np.testing.assert_allclose(
                    getattr(message.mixture, field), getattr(estimate, field), rtol=1e-12
                )
    for key in (
        'predict_ms_median',
        'predict_ms_max',
        'predict_cpu_ms_median',
        'publish_ms_median',
    ):
        assert float(values[key]) > 0

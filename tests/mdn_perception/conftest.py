"""Model tests train tiny models; keep torch to one thread (the machine is shared)."""

import numpy as np
import pytest
import torch

torch.set_num_threads(1)


def ambiguous_problem(n: int = 1200, seed: int = 0, inputs: int = 4):
    """y = +-(1 + 2 u) with a fair random sign the inputs cannot see: two modes per input."""
    rng = np.random.default_rng(seed)
    u = rng.random(n)
    sign = rng.choice([-1.0, 1.0], size=n)
    y = sign * (1.0 + 2.0 * u) + 0.05 * rng.standard_normal(n)
    x = np.column_stack([u * 10.0 + 3.0] + [rng.normal(size=n) for _ in range(inputs - 1)])
    return x.astype(np.float32), y


@pytest.fixture(scope='session')
def tiny_models():
    """One small MDN and NN of position, trained once for the file and predictor tests."""
    from mdn_perception.training import TrainConfig, train_model

    x, y = ambiguous_problem(inputs=6)
    small = dict(hidden_layers=1, units=16, epochs=5, patience=5, l2=0.1, seed=3)
    mdn, _ = train_model(TrainConfig(kind='mdn', components=3, **small), x, y, 'position', False)
    nn_model, _ = train_model(TrainConfig(kind='nn', **small), x, y, 'position', False)
    return {'mdn': mdn, 'nn': nn_model, 'x': x, 'y': y}

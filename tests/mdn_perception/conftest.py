"""Model tests train tiny models; keep torch to one thread (the machine is shared)."""

import pytest
import torch
from mdn_problems import ambiguous_problem

torch.set_num_threads(1)


@pytest.fixture(scope='session')
def tiny_models():
    """One small MDN and NN of position, trained once for the file and predictor tests."""
    from mdn_perception.training import TrainConfig, train_model

    x, y = ambiguous_problem(inputs=6)
    small = dict(hidden_layers=1, units=16, epochs=5, patience=5, l2=0.1, seed=3)
    mdn, _ = train_model(TrainConfig(kind='mdn', components=3, **small), x, y, 'position', False)
    nn_model, _ = train_model(TrainConfig(kind='nn', **small), x, y, 'position', False)
    return {'mdn': mdn, 'nn': nn_model, 'x': x, 'y': y}

"""Model tests train tiny models; keep torch to one thread (the machine is shared)."""

import pytest
import torch
from predictor_support import train_tiny_models

torch.set_num_threads(1)


@pytest.fixture(scope='module')
def model_dir(tmp_path_factory):
    """A folder of tiny position, orientation and curvature models for the predictor's tests."""
    directory = tmp_path_factory.mktemp('models')
    train_tiny_models(directory)
    return directory

"""The torch networks of the paper: a shared body, an MDN head and a regression head.

ROS-free. Networks work in standardised units (the model classes in ``neural``
standardise inputs and targets); hidden layers are dense -> batchnorm -> ELU ->
dropout, as in the paper's Methods.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional

#: Wrapped-normal terms y + k * 2 pi, k in -WRAP_TERMS..WRAP_TERMS, in the wrap-aware NLL.
WRAP_TERMS = 3
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)
TWO_PI = 2.0 * math.pi


class Body(nn.Module):
    """``hidden_layers`` blocks of dense -> batchnorm -> ELU -> dropout."""

    def __init__(self, inputs: int, hidden_layers: int, units: int, dropout: float):
        super().__init__()
        blocks = []
        width = inputs
        for _ in range(hidden_layers):
            blocks += [
                nn.Linear(width, units),
                nn.BatchNorm1d(units),
                nn.ELU(),
                nn.Dropout(dropout),
            ]
            width = units
        self.layers = nn.Sequential(*blocks)
        self.width = width

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.layers(x)


def l2_parameters(module: nn.Module) -> list[torch.Tensor]:
    """What the paper's L2 penalty covers: dense-layer weights and batchnorm gammas (no biases)."""
    found = []
    for layer in module.modules():
        if isinstance(layer, (nn.Linear, nn.BatchNorm1d)):
            found.append(layer.weight)
    return found


class MixtureDensityNetwork(nn.Module):
    """Body plus three heads: K means (dense), log-weights (dense + log-softmax),
    sigmas (dense + softplus + ``sigma_floor``)."""

    def __init__(
        self,
        inputs: int,
        hidden_layers: int,
        units: int,
        dropout: float,
        components: int,
        sigma_floor: float,
    ):
        super().__init__()
        self.body = Body(inputs, hidden_layers, units, dropout)
        self.means = nn.Linear(self.body.width, components)
        self.logits = nn.Linear(self.body.width, components)
        self.sigmas = nn.Linear(self.body.width, components)
        self.sigma_floor = sigma_floor

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(log_weights, means, sigmas), each (N, K), in standardised target units."""
        features = self.body(x)
        log_weights = functional.log_softmax(self.logits(features), dim=-1)
        sigmas = functional.softplus(self.sigmas(features)) + self.sigma_floor
        return log_weights, self.means(features), sigmas


def mixture_nll(
    log_weights: torch.Tensor,
    means: torch.Tensor,
    sigmas: torch.Tensor,
    y: torch.Tensor,
    wrapped: bool = False,
) -> torch.Tensor:
    """Mean negative log-likelihood of ``y`` (N,), entirely in log space (logsumexp).

    ``wrapped``: each component is a normal wrapped with period 2 pi (the target is an angle
    scaled so that its period is 2 pi), summed over 2 * WRAP_TERMS + 1 images.
    """
    y = y[:, None]
    if wrapped:
        shifts = torch.arange(-WRAP_TERMS, WRAP_TERMS + 1, dtype=y.dtype, device=y.device)
        z = (y[..., None] + TWO_PI * shifts - means[..., None]) / sigmas[..., None]
        component = torch.logsumexp(-0.5 * z * z, dim=-1) - torch.log(sigmas) - _LOG_SQRT_2PI
    else:
        z = (y - means) / sigmas
        component = -0.5 * z * z - torch.log(sigmas) - _LOG_SQRT_2PI
    return -torch.logsumexp(log_weights + component, dim=-1).mean()


class RegressionNetwork(nn.Module):
    """Body plus one linear output: the paper's NN regressor."""

    def __init__(self, inputs: int, hidden_layers: int, units: int, dropout: float):
        super().__init__()
        self.body = Body(inputs, hidden_layers, units, dropout)
        self.output = nn.Linear(self.body.width, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.output(self.body(x))[:, 0]


def regression_mse(prediction: torch.Tensor, y: torch.Tensor, wrapped: bool = False):
    """Mean squared error; ``wrapped``: of the difference taken the short way round 2 pi."""
    error = prediction - y
    if wrapped:
        error = torch.remainder(error + math.pi, TWO_PI) - math.pi
    return (error * error).mean()

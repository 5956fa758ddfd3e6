"""The two neural kinds, 'mdn' and 'nn': networks wrapped with their normalisation.

ROS-free. Inputs and targets are standardised inside the model, so a model
takes raw displacements in pixels and returns the paper's units. With a
period (wrap-aware orientation) the target is not centred but scaled so that
its period is 2 pi, and the networks' losses wrap (see ``networks``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from .mixture import Mixture
from .networks import MixtureDensityNetwork, RegressionNetwork
from .trained import TrainedModel, register_kind


@dataclass
class Normalisation:
    """x_std = (x - x_mean) / x_scale; y_std = (y - y_center) / y_scale."""

    x_mean: np.ndarray
    x_scale: np.ndarray
    y_center: float
    y_scale: float
    period: float | None = None

    @classmethod
    def fit(cls, x: np.ndarray, y: np.ndarray, period: float | None = None) -> Normalisation:
        """From training data; constant inputs get scale 1, a periodic target period 2 pi."""
        x = np.asarray(x, dtype=np.float64)
        x_mean = x.mean(axis=0)
        x_scale = x.std(axis=0)
        x_scale[x_scale < 1e-6] = 1.0
        if period is not None:
            return cls(x_mean, x_scale, 0.0, period / (2.0 * math.pi), period)
        y_scale = float(np.std(y))
        return cls(x_mean, x_scale, float(np.mean(y)), y_scale if y_scale > 0 else 1.0)

    def state(self) -> dict:
        return {
            'x_mean': torch.as_tensor(self.x_mean, dtype=torch.float32),
            'x_scale': torch.as_tensor(self.x_scale, dtype=torch.float32),
            'y_center': float(self.y_center),
            'y_scale': float(self.y_scale),
            'period': self.period,
        }

    @classmethod
    def from_state(cls, state: dict) -> Normalisation:
        return cls(
            state['x_mean'].numpy().astype(np.float64),
            state['x_scale'].numpy().astype(np.float64),
            float(state['y_center']),
            float(state['y_scale']),
            None if state['period'] is None else float(state['period']),
        )


class NeuralModel(TrainedModel):
    """A torch network of one quantity with its normalisation (base of 'mdn' and 'nn')."""

    def __init__(self, quantity: str, input_length: int, config: dict, norm: Normalisation):
        super().__init__(quantity, input_length, config)
        if norm.x_mean.shape != (self.input_length,):
            raise ValueError(
                f'normalisation is for {norm.x_mean.shape[0]} inputs, model for {input_length}'
            )
        self.norm = norm
        self.network = self.build_network()
        self._x_mean = torch.as_tensor(norm.x_mean, dtype=torch.float32)
        self._x_scale = torch.as_tensor(norm.x_scale, dtype=torch.float32)
        self.network.eval()

    def build_network(self) -> torch.nn.Module:
        raise NotImplementedError

    @property
    def period(self) -> float | None:
        return self.norm.period

    def standardise_x(self, x) -> torch.Tensor:
        return (torch.as_tensor(x, dtype=torch.float32) - self._x_mean) / self._x_scale

    def standardise_y(self, y) -> torch.Tensor:
        y = np.asarray(y, dtype=np.float64)
        if self.period is not None:
            y = (y + 0.5 * self.period) % self.period - 0.5 * self.period
        return torch.as_tensor((y - self.norm.y_center) / self.norm.y_scale, dtype=torch.float32)

    def state(self) -> dict:
        return {
            **self.metadata(),
            'normalisation': self.norm.state(),
            'network': self.network.state_dict(),
        }

    @classmethod
    def from_state(cls, state: dict) -> NeuralModel:
        model = cls(
            state['quantity'],
            state['input_length'],
            state['config'],
            Normalisation.from_state(state['normalisation']),
        )
        model.network.load_state_dict(state['network'], strict=True)
        model.network.eval()
        return model

    def _forward(self, x):
        x = self.check_input(x)
        if self.network.training:
            self.network.eval()
        with torch.inference_mode():
            return self.network(self.standardise_x(torch.from_numpy(x)))


class MDNModel(NeuralModel):
    """A mixture density network: K Gaussian (or wrapped-Gaussian) components."""

    def build_network(self) -> torch.nn.Module:
        c = self.config
        return MixtureDensityNetwork(
            self.input_length,
            int(c['hidden_layers']),
            int(c['units']),
            float(c['dropout']),
            int(c['components']),
            float(c['sigma_floor']),
        )

    def predict(self, x) -> Mixture:
        log_weights, means, sigmas = self._forward(x)
        scale = self.norm.y_scale
        return Mixture(
            torch.exp(log_weights).double().numpy(),
            means.double().numpy() * scale + self.norm.y_center,
            sigmas.double().numpy() * scale,
            period=self.period,
        )


class NNModel(NeuralModel):
    """The NN regressor: one component whose sigma is the validation RMS residual."""

    def __init__(self, quantity, input_length, config, norm, residual_rms: float = 1.0):
        super().__init__(quantity, input_length, config, norm)
        self.residual_rms = float(residual_rms)

    def build_network(self) -> torch.nn.Module:
        c = self.config
        return RegressionNetwork(
            self.input_length, int(c['hidden_layers']), int(c['units']), float(c['dropout'])
        )

    def predict(self, x) -> Mixture:
        prediction = self._forward(x).double().numpy()
        means = prediction * self.norm.y_scale + self.norm.y_center
        ones = np.ones((means.shape[0], 1))
        return Mixture(ones, means[:, None], ones * self.residual_rms, period=self.period)

    def state(self) -> dict:
        return {**super().state(), 'residual_rms': self.residual_rms}

    @classmethod
    def from_state(cls, state: dict) -> NNModel:
        model = super().from_state(state)
        model.residual_rms = float(state['residual_rms'])
        return model


register_kind('mdn', MDNModel)
register_kind('nn', NNModel)

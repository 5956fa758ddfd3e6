"""The two neural kinds, 'mdn' and 'nn': networks wrapped with their normalisation.

ROS-free. Inputs and targets are standardised inside the model, so a model
takes raw displacements in pixels and returns the paper's units. With a
period (wrap-aware orientation) the target is not centred but scaled so that
its period is 2 pi, and the networks' losses wrap (see ``networks``).

A few taps at a time (the predictor's case) go through a folded numpy copy of
the network instead of torch: batchnorm and the input standardisation folded
into the dense layers (in float64, stored as float32 like torch's), the heads in
one matrix. Same numbers, a fraction of torch's per-call overhead; batches above
SMALL_BATCH use torch. ``StackedForward`` runs the folded networks of several models
that take the same taps together (the predictor's three quantities): one matrix product
for all their first layers, then each model's own layers and heads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from .mixture import Mixture
from .networks import MixtureDensityNetwork, RegressionNetwork
from .trained import TrainedModel, register_kind

#: Batches of at most this many taps use the folded numpy forward pass.
SMALL_BATCH = 32


def _elu(h: np.ndarray) -> np.ndarray:
    return np.where(h > 0.0, h, np.expm1(np.minimum(h, 0.0)))


def mdn_outputs(z: np.ndarray, k: int, sigma_floor: float) -> tuple[np.ndarray, ...]:
    """(log_weights, means, sigmas) in standardised units from an MDN's head pre-activations
    ``z`` (rows, 3K: means, logits, sigmas): log-softmax and softplus + floor, as in torch."""
    means, logits, sigmas = z[:, :k], z[:, k : 2 * k], z[:, 2 * k :]
    peak = logits.max(axis=1, keepdims=True)
    log_weights = logits - peak - np.log(np.exp(logits - peak).sum(axis=1, keepdims=True))
    return log_weights, means, np.logaddexp(0.0, sigmas) + sigma_floor


def mdn_components(outputs, scale, centre, sigma_scale) -> tuple[np.ndarray, ...]:
    """(weights, means, sigmas) in paper units from ``mdn_outputs``; the target's ``scale``,
    ``centre`` and the calibrated ``sigma_scale`` are numbers or (rows, 1) columns."""
    log_weights, means, sigmas = outputs
    return np.exp(log_weights), means * scale + centre, sigmas * (scale * sigma_scale)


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
        self._folded = None

    def build_network(self) -> torch.nn.Module:
        raise NotImplementedError

    def head_layers(self) -> list[torch.nn.Linear]:
        """The output layers, in the order ``split_heads`` reads their concatenation."""
        raise NotImplementedError

    def split_heads(self, z: np.ndarray) -> tuple[np.ndarray, ...]:
        """The network's outputs from the heads' concatenated pre-activations ``z``."""
        raise NotImplementedError

    def components(self, outputs: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
        """(weights, means, sigmas), each (N, K), in paper units from the network's outputs."""
        raise NotImplementedError

    def mixture_arrays(self, x):
        return self.components(self._forward(x))

    def predict(self, x) -> Mixture:
        return Mixture(*self.mixture_arrays(x), period=self.period)

    def target_spread(self) -> tuple[float, float] | None:
        if self.period is not None:
            return None
        return self.norm.y_center, self.norm.y_scale

    def weights_changed(self) -> None:
        """Drop the folded copy; call after changing the network's weights."""
        self._folded = None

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
        model.weights_changed()
        return model

    def _forward(self, x) -> tuple[np.ndarray, ...]:
        """The network's outputs (float64 numpy) for raw inputs ``x``."""
        x = self.check_input(x)
        if len(x) <= SMALL_BATCH:
            return self._folded_forward(x)
        if self.network.training:
            self.network.eval()
        with torch.inference_mode():
            out = self.network(self.standardise_x(torch.from_numpy(x)))
        out = out if isinstance(out, tuple) else (out,)
        return tuple(t.double().numpy() for t in out)

    def _fold(self):
        """Dense layers with batchnorm (eval) and, for the first, standardisation folded in."""
        body = []
        modules = list(self.network.body.layers)
        for linear, norm in zip(modules[0::4], modules[1::4], strict=True):
            scale = (norm.weight / torch.sqrt(norm.running_var + norm.eps)).double()
            weight = linear.weight.double() * scale[:, None]
            bias = (linear.bias.double() - norm.running_mean.double()) * scale
            body.append([weight.numpy().T, (bias + norm.bias.double()).numpy()])
        first, bias = body[0]
        first = first / self.norm.x_scale[:, None]
        body[0] = [first, bias - self.norm.x_mean @ first]
        heads = self.head_layers()
        weight = np.concatenate([h.weight.double().numpy() for h in heads]).T
        bias = np.concatenate([h.bias.double().numpy() for h in heads])
        # Folded in float64, kept in float32 (torch's precision): half the memory a tap reads.
        body = [[w.astype(np.float32, order='C'), b.astype(np.float32)] for w, b in body]
        return body, weight.astype(np.float32, order='C'), bias.astype(np.float32)

    def folded(self):
        """(body [[weight, bias], ...], head weight, head bias): the folded float32 network."""
        if self._folded is None:
            with torch.no_grad():
                self._folded = self._fold()
        return self._folded

    def _folded_forward(self, x: np.ndarray) -> tuple[np.ndarray, ...]:
        body, head_weight, head_bias = self.folded()
        h = x
        for weight, bias in body:
            h = _elu(h @ weight + bias)
        return self.split_heads((h @ head_weight + head_bias).astype(np.float64))


class MDNModel(NeuralModel):
    """A mixture density network: K Gaussian (or wrapped-Gaussian) components.

    ``sigma_scale`` multiplies every predicted sigma: the temperature that training fits on
    its validation split (calibration.py); 1.0 for an uncalibrated model.
    """

    sigma_scale = 1.0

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

    def head_layers(self) -> list[torch.nn.Linear]:
        return [self.network.means, self.network.logits, self.network.sigmas]

    def split_heads(self, z: np.ndarray) -> tuple[np.ndarray, ...]:
        return mdn_outputs(z, z.shape[1] // 3, self.network.sigma_floor)

    def components(self, outputs):
        return mdn_components(outputs, self.norm.y_scale, self.norm.y_center, self.sigma_scale)

    def state(self) -> dict:
        return {**super().state(), 'sigma_scale': self.sigma_scale}

    @classmethod
    def from_state(cls, state: dict) -> MDNModel:
        model = super().from_state(state)
        # Files written before calibration existed carry no factor: they are uncalibrated.
        sigma_scale = float(state.get('sigma_scale', 1.0))
        if not (math.isfinite(sigma_scale) and sigma_scale > 0):
            raise ValueError(f'sigma_scale must be positive and finite, got {sigma_scale}')
        model.sigma_scale = sigma_scale
        return model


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

    def head_layers(self) -> list[torch.nn.Linear]:
        return [self.network.output]

    def split_heads(self, z: np.ndarray) -> tuple[np.ndarray, ...]:
        return (z[:, 0],)

    def components(self, outputs):
        (prediction,) = outputs
        means = prediction * self.norm.y_scale + self.norm.y_center
        ones = np.ones((means.shape[0], 1))
        return ones, means[:, None], ones * self.residual_rms

    def state(self) -> dict:
        return {**super().state(), 'residual_rms': self.residual_rms}

    @classmethod
    def from_state(cls, state: dict) -> NNModel:
        model = super().from_state(state)
        model.residual_rms = float(state['residual_rms'])
        return model


class StackedForward:
    """The folded networks of several neural models on the same taps, run as one pass.

    Their first layers are one matrix (inputs x all their first-layer units): one product
    and one ELU for all; then each model's own further layers and head product; then the
    heads of all MDNs with the same K and sigma floor in one go (``mdn_outputs`` and
    ``mdn_components`` on their rows stacked). Equal to each model's own folded pass up to
    float32 rounding.
    """

    def __init__(self, models: list[NeuralModel]):
        folded = [model.folded() for model in models]
        firsts = [body[0] for body, _, _ in folded]
        self.weight = np.ascontiguousarray(np.concatenate([w for w, _ in firsts], axis=1))
        self.bias = np.concatenate([b for _, b in firsts])
        edges = np.cumsum([0] + [w.shape[1] for w, _ in firsts])
        self.parts = [
            (slice(int(start), int(stop)), body[1:], head_weight, head_bias)
            for (body, head_weight, head_bias), start, stop in zip(
                folded, edges[:-1], edges[1:], strict=True
            )
        ]
        self.models = models
        groups: dict[tuple, list[int]] = {}
        for index, model in enumerate(models):
            if isinstance(model, MDNModel):
                key = (int(model.config['components']), model.network.sigma_floor)
                groups.setdefault(key, []).append(index)
        self.mdn_groups = []
        for (k, floor), indices in groups.items():
            members = [models[i] for i in indices]
            columns = [
                np.array(values, dtype=np.float64)[:, None]
                for values in (
                    [m.norm.y_scale for m in members],
                    [m.norm.y_center for m in members],
                    [m.sigma_scale for m in members],
                )
            ]
            self.mdn_groups.append((indices, k, floor, columns))
        self.others = [i for i, m in enumerate(models) if not isinstance(m, MDNModel)]

    def __call__(self, x: np.ndarray) -> list[tuple[np.ndarray, ...]]:
        """Per model, (weights, means, sigmas) in paper units for float32 taps ``x`` (N, L)."""
        first = _elu(x @ self.weight + self.bias)
        heads = []
        for columns, body, head_weight, head_bias in self.parts:
            h = first[:, columns]
            for weight, bias in body:
                h = _elu(h @ weight + bias)
            heads.append(h @ head_weight + head_bias)
        out = [None] * len(self.models)
        n = len(x)
        for indices, k, floor, columns in self.mdn_groups:
            z = np.concatenate([heads[i] for i in indices]).astype(np.float64)
            if n > 1:
                columns = [np.repeat(column, n, axis=0) for column in columns]
            stacked = mdn_components(mdn_outputs(z, k, floor), *columns)
            for row, index in enumerate(indices):
                rows = slice(row * n, (row + 1) * n)
                out[index] = tuple(values[rows] for values in stacked)
        for index in self.others:
            model = self.models[index]
            out[index] = model.components(model.split_heads(heads[index].astype(np.float64)))
        return out


register_kind('mdn', MDNModel)
register_kind('nn', NNModel)

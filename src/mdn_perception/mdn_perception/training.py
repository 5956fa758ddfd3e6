"""Training the neural kinds as the paper does, with early stopping.

ROS-free. Adam at 1e-3, learning rate decayed by 0.5 every 10 000 steps
(continuously, lr = lr0 * 0.5 ** (step / 10000), as TensorFlow's
ExponentialDecay), batch 256, up to 2000 epochs, stopping when the validation
loss has not improved for ``patience`` epochs and keeping the best epoch's
weights. The loss is the mean NLL (MDN) or MSE (NN) in standardised units plus
``l2 * sum(w ** 2) / n_train`` over dense weights and batchnorm gammas (the
paper's L2 coefficient, 0.1-10, read as a Gaussian prior's precision over the
whole data set; applied through Adam's coupled weight decay, which has the
same gradient). Deterministic under ``seed`` for a given thread count.

An MDN is then calibrated (``calibrate``, on by default): one factor on every
predicted sigma, fitted on the validation split by maximum likelihood
(calibration.py), so that its intervals and entropies are not those of a
network still widened by dropout. The model keeps the training inputs' per-input range
(``input_spread``), which its file stores and the predictor checks taps against.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, fields

import numpy as np
import torch
from tqdm import tqdm

from .calibration import fit_sigma_scale
from .data import default_period
from .mixture import difference
from .networks import l2_parameters, mixture_nll, regression_mse
from .neural import MDNModel, NeuralModel, NNModel, Normalisation
from .trained import InputSpread, TrainedModel

ORIENTATION_MODES = ('linear', 'wrap')
NEURAL_KINDS = {'mdn': MDNModel, 'nn': NNModel}


@dataclass
class TrainConfig:
    """Hyperparameters of one training run (the Optuna search varies the first five)."""

    kind: str = 'mdn'
    hidden_layers: int = 2
    units: int = 256
    dropout: float = 0.1
    l2: float = 1.0
    components: int = 5
    epochs: int = 2000
    patience: int = 30
    batch_size: int = 256
    lr: float = 1e-3
    decay_rate: float = 0.5
    decay_steps: int = 10_000
    val_fraction: float = 0.1
    seed: int = 0
    orientation_mode: str = 'linear'
    sigma_floor: float = 1e-3
    calibrate: bool = True

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        """ValueError naming the first out-of-range field."""
        checks = [
            (self.kind in NEURAL_KINDS or self.kind == 'gp', f'kind {self.kind!r} unknown'),
            (self.hidden_layers >= 1, 'hidden_layers must be >= 1'),
            (self.units >= 1, 'units must be >= 1'),
            (0.0 <= self.dropout < 1.0, 'dropout must lie in [0, 1)'),
            (self.l2 >= 0.0, 'l2 must be >= 0'),
            (self.components >= 1, 'components must be >= 1'),
            (self.epochs >= 1, 'epochs must be >= 1'),
            (self.patience >= 1, 'patience must be >= 1'),
            (self.batch_size >= 2, 'batch_size must be >= 2 (batchnorm)'),
            (self.lr > 0.0, 'lr must be > 0'),
            (0.0 < self.decay_rate <= 1.0, 'decay_rate must lie in (0, 1]'),
            (self.decay_steps >= 1, 'decay_steps must be >= 1'),
            (0.0 <= self.val_fraction < 1.0, 'val_fraction must lie in [0, 1)'),
            (self.orientation_mode in ORIENTATION_MODES, 'orientation_mode: linear or wrap'),
            (self.sigma_floor > 0.0, 'sigma_floor must be > 0'),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(f'TrainConfig: {message}')

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> TrainConfig:
        """From a dict (e.g. a --config JSON); unknown keys are an error, not ignored."""
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise ValueError(f'TrainConfig: unknown field(s) {", ".join(unknown)}')
        return cls(**values)


#: ``train_model``'s ``label_period`` when the caller declares none: the quantity's default.
QUANTITY_DEFAULT = 'quantity default'


def period_for(
    config: TrainConfig, quantity_name: str, label_period=QUANTITY_DEFAULT
) -> float | None:
    """The model output's period: in 'wrap' mode the label's (``label_period``, by default the
    quantity's: orientation 180 deg), else None (a linear target)."""
    if label_period == QUANTITY_DEFAULT:
        label_period = default_period(quantity_name)
    return label_period if config.orientation_mode == 'wrap' else None


def _split(n: int, fraction: float, rng: np.random.Generator):
    order = rng.permutation(n)
    n_val = int(round(n * fraction))
    if fraction > 0 and (n_val < 2 or n - n_val < 2):
        raise ValueError(f'cannot hold out {fraction:.0%} of {n} rows for validation')
    return order[n_val:], order[:n_val]


def _loss(model: NeuralModel, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    wrapped = model.period is not None
    if isinstance(model, MDNModel):
        return mixture_nll(*model.network(x), y, wrapped=wrapped)
    return regression_mse(model.network(x), y, wrapped=wrapped)


def train_model(
    config: TrainConfig,
    x,
    y,
    quantity: str,
    progress: bool = True,
    label_period=QUANTITY_DEFAULT,
) -> tuple[TrainedModel, dict]:
    """Train one model of ``quantity`` on inputs ``x`` (N, L) pixels and labels ``y`` (N,).

    ``label_period``: the labels' period in the paper's unit (None: linear), as the data set
    declares it (``data.dataset_period``); by default the quantity's. The model keeps it
    (``label_period``, saved in its file) and, in 'wrap' mode, wraps its output with it.

    Returns the model (best validation epoch's weights) and a history dict: per-epoch
    ``train_loss`` and ``val_loss`` (standardised units), ``best_epoch``, ``epochs_run``,
    ``stopped_early``, ``steps`` and ``seconds``; for a calibrated MDN, ``sigma_scale``.
    """
    if config.kind not in NEURAL_KINDS:
        raise ValueError(f'train_model trains {", ".join(NEURAL_KINDS)}; got {config.kind!r}')
    x = np.asarray(x, dtype=np.float32)
    y = np.asarray(y, dtype=np.float64)
    if x.ndim != 2 or y.shape != (x.shape[0],):
        raise ValueError(f'x must be (N, L) and y (N,); got {x.shape} and {y.shape}')
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ValueError('training data contain NaN or inf')
    started = time.perf_counter()
    rng = np.random.default_rng(config.seed)
    torch.manual_seed(config.seed)
    train_rows, val_rows = _split(len(y), config.val_fraction, rng)
    norm = Normalisation.fit(
        x[train_rows], y[train_rows], period_for(config, quantity, label_period)
    )
    model = NEURAL_KINDS[config.kind](quantity, x.shape[1], config.to_dict(), norm)
    if label_period != QUANTITY_DEFAULT:
        model.label_period = label_period
    # Every row, validation included: the predictor refuses taps well outside these.
    model.input_spread = InputSpread.of(x)
    x_all = model.standardise_x(x)
    y_all = model.standardise_y(y)
    x_train, y_train = x_all[train_rows], y_all[train_rows]
    x_val, y_val = x_all[val_rows], y_all[val_rows]

    network = model.network
    # L2 as Adam's (coupled) weight decay: it adds 2 * l2 / n_train * w to the gradient of
    # each penalised weight, exactly the gradient of the penalty term, without computing it.
    penalised = {id(p) for p in l2_parameters(network)}
    groups = [
        {
            'params': [p for p in network.parameters() if id(p) in penalised],
            'weight_decay': 2.0 * config.l2 / len(train_rows),
        },
        {'params': [p for p in network.parameters() if id(p) not in penalised]},
    ]
    optimiser = torch.optim.Adam(groups, lr=config.lr)
    schedule = torch.optim.lr_scheduler.LambdaLR(
        optimiser, lambda step: config.decay_rate ** (step / config.decay_steps)
    )
    generator = torch.Generator().manual_seed(config.seed)
    n_train = len(train_rows)
    batches = max(1, n_train // config.batch_size)  # drop the ragged last batch (batchnorm)
    history = {'train_loss': [], 'val_loss': []}
    best = (math.inf, -1, None)
    steps = 0
    bar = tqdm(range(config.epochs), desc=f'{config.kind} {quantity}', disable=not progress)
    for epoch in bar:
        network.train()
        order = torch.randperm(n_train, generator=generator)
        total = 0.0
        for batch in range(batches):
            rows = order[batch * config.batch_size : (batch + 1) * config.batch_size]
            loss = _loss(model, x_train[rows], y_train[rows])
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
            schedule.step()
            steps += 1
            total += float(loss.detach())
        history['train_loss'].append(total / batches)
        if len(val_rows):
            network.eval()
            with torch.no_grad():
                val = float(_loss(model, x_val, y_val))
            history['val_loss'].append(val)
            if val < best[0]:
                best = (val, epoch, _copy_state(network))
            bar.set_postfix(train=f'{total / batches:.3f}', val=f'{val:.3f}', best=best[1])
            if epoch - best[1] >= config.patience:
                break
        else:
            bar.set_postfix(train=f'{total / batches:.3f}')
    bar.close()
    if best[2] is not None:
        network.load_state_dict(best[2])
    network.eval()
    model.weights_changed()
    if isinstance(model, NNModel):
        rows = val_rows if len(val_rows) else train_rows
        residual = difference(model.predict(x[rows]).mean(), y[rows], model.period)
        model.residual_rms = float(np.sqrt(np.mean(residual**2)))
    if isinstance(model, MDNModel) and config.calibrate and len(val_rows):
        model.sigma_scale = fit_sigma_scale(model.predict(x[val_rows]), y[val_rows])
        history['sigma_scale'] = model.sigma_scale
    epochs_run = len(history['train_loss'])
    history.update(
        best_epoch=best[1] if best[2] is not None else epochs_run - 1,
        epochs_run=epochs_run,
        stopped_early=epochs_run < config.epochs,
        steps=steps,
        seconds=time.perf_counter() - started,
    )
    return model, history


def _copy_state(network: torch.nn.Module) -> dict:
    return {name: value.detach().clone() for name, value in network.state_dict().items()}


def validation_loss(model: TrainedModel, x, y) -> float:
    """The loss Bayesian optimisation compares, in the paper's units: MDN mean NLL, else MSE.

    MSE of the mixture mean (the NN's output, the GP's predictive mean); errors wrap with
    the model's period.
    """
    mixture = model.predict(x)
    y = np.asarray(y, dtype=np.float64)
    if model.kind == 'mdn':
        return float(-np.mean(mixture.log_likelihood(y)))
    error = difference(mixture.mean(), y, mixture.period)
    return float(np.mean(error**2))

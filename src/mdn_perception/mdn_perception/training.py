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


#: The built-in search (``search_defaults``): what it tries for each setting nobody gave.
#: L2 from the simulator's 1.0 down to 0.01 (the paper's range starts at 0.1; a real sensor's
#: data wanted 0.01, issue 22), two learning rates, and patience in optimiser steps, turned
#: into epochs for the data set's size (a small set has few steps per epoch, so it waits more
#: epochs: 1000 steps is 33 epochs at 9000 taps, about today's 30, and 77 at 3700).
SEARCH_L2 = (1.0, 0.1, 0.01)
SEARCH_LR = (1e-3, 3e-3)
SEARCH_PATIENCE_STEPS = (1000, 2000)
#: The share of the training taps each candidate is scored on (never the test set).
SEARCH_VALIDATION_FRACTION = 0.2
#: Each candidate trains for at most this many optimiser steps (bounds the search's time:
#: about 1 min per candidate at 9000 taps on one core) and epochs (a small set's epoch is one
#: step plus a validation pass, so steps alone do not bound it).
SEARCH_MAX_STEPS = 3000
SEARCH_MAX_EPOCHS = 400
#: Patience is at most this many epochs, however few steps an epoch has.
MAX_PATIENCE_EPOCHS = 160
#: A longer patience is chosen only when it lowers the validation loss by more than this
#: (standardised units: nats per tap for an MDN); otherwise the shorter one, which stops
#: sooner, is as good.
SEARCH_PATIENCE_TOLERANCE = 0.01


def patience_epochs(steps: int, rows: int, config: TrainConfig) -> int:
    """Patience of ``steps`` optimiser steps as epochs for ``rows`` training taps, in
    [5, MAX_PATIENCE_EPOCHS]."""
    n_train = rows - int(round(rows * config.val_fraction))
    per_epoch = max(1, n_train // config.batch_size)
    return min(MAX_PATIENCE_EPOCHS, max(5, math.ceil(steps / per_epoch)))


def stopped_loss(val_loss, patience: int) -> tuple[float, int]:
    """(best loss, its epoch) had early stopping with ``patience`` epochs run on the curve
    ``val_loss`` (a longer run's): what that shorter patience would have kept."""
    best, best_epoch = math.inf, -1
    for epoch, value in enumerate(val_loss):
        if value < best:
            best, best_epoch = value, epoch
        elif epoch - best_epoch >= patience:
            break
    return best, best_epoch


def search_defaults(
    base: TrainConfig,
    x,
    y,
    quantity: str,
    searched=('l2', 'lr', 'patience'),
    label_period=QUANTITY_DEFAULT,
    progress: bool = True,
) -> dict:
    """Choose the ``searched`` settings of ``base`` by validation loss on the training taps.

    L2 (SEARCH_L2) is tried first at the base learning rate, then the other learning rates
    (SEARCH_LR) at the best L2; each candidate trains on 80 % of the taps for at most
    SEARCH_MAX_STEPS steps and SEARCH_MAX_EPOCHS epochs, stopping on the other 20 %
    (SEARCH_VALIDATION_FRACTION) with the longest patience, and the shorter patiences are
    read off its validation curve (``stopped_loss``). Patiences are SEARCH_PATIENCE_STEPS in
    steps, as epochs of this data set (``patience_epochs``). A setting not in ``searched``
    keeps ``base``'s value. Returns {'chosen': {setting: value}, 'tried': [one row per
    candidate and patience], 'seconds', 'rows', 'validation_fraction', 'max_steps'}; the rows
    carry l2, lr, patience, epochs, best_epoch and val_loss (the chosen one ``chosen``: True).
    """
    unknown = set(searched) - {'l2', 'lr', 'patience'}
    if unknown:
        raise ValueError(f'search_defaults searches l2, lr and patience, not {sorted(unknown)}')
    started = time.perf_counter()
    rows = len(y)
    if 'patience' in searched:
        patiences = sorted({patience_epochs(p, rows, base) for p in SEARCH_PATIENCE_STEPS})
    else:
        patiences = [base.patience]
    probe = TrainConfig.from_dict(
        {**base.to_dict(), 'val_fraction': SEARCH_VALIDATION_FRACTION, 'calibrate': False}
    )
    per_epoch = max(1, (rows - int(round(rows * probe.val_fraction))) // probe.batch_size)
    epochs = max(max(patiences) + 1, SEARCH_MAX_STEPS // per_epoch)
    epochs = min(base.epochs, SEARCH_MAX_EPOCHS, epochs)
    l2s = SEARCH_L2 if 'l2' in searched else (base.l2,)
    lrs = SEARCH_LR if 'lr' in searched else (base.lr,)
    plan = [(l2, lrs[0]) for l2 in l2s]
    tried = []
    bar = tqdm(
        total=len(l2s) + len(lrs) - 1, desc=f'choosing {quantity} settings', disable=not progress
    )
    while plan:
        l2, lr = plan.pop(0)
        config = TrainConfig.from_dict(
            {**probe.to_dict(), 'l2': l2, 'lr': lr, 'patience': max(patiences), 'epochs': epochs}
        )
        _, history = train_model(config, x, y, quantity, False, label_period)
        for patience in patiences:
            loss, best_epoch = stopped_loss(history['val_loss'], patience)
            tried.append(
                dict(
                    l2=l2,
                    lr=lr,
                    patience=patience,
                    epochs=history['epochs_run'],
                    best_epoch=best_epoch,
                    val_loss=loss,
                )
            )
        bar.update(1)
        bar.set_postfix(l2=f'{l2:g}', lr=f'{lr:g}', val=f'{min(r["val_loss"] for r in tried):.3f}')
        if not plan and lr == lrs[0] and len(lrs) > 1:
            best_l2 = min(tried, key=lambda r: r['val_loss'])['l2']
            plan = [(best_l2, other) for other in lrs[1:]]
    bar.close()
    best = min(r['val_loss'] for r in tried)
    # The shortest patience within the tolerance of the best, then the lowest loss.
    chosen = min(
        (r for r in tried if r['val_loss'] <= best + SEARCH_PATIENCE_TOLERANCE),
        key=lambda r: (r['patience'], r['val_loss']),
    )
    for row in tried:
        row['chosen'] = row is chosen
    return {
        'chosen': {name: chosen[name] for name in searched},
        'tried': tried,
        'seconds': time.perf_counter() - started,
        'rows': rows,
        'validation_fraction': SEARCH_VALIDATION_FRACTION,
        'max_steps': SEARCH_MAX_STEPS,
    }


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

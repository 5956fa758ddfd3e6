"""Bayesian optimisation of a model's hyperparameters, as the paper's Methods, with Optuna.

ROS-free. One study optimises one kind ('mdn', 'nn', 'gp') of one quantity: each trial
trains on a fixed 80 % of the training data and scores the other 20 % by the logmod of the
validation loss, ``f(x) = sign(x) log(1 + |x|)`` of the MSE (GP, NN) or the mean NLL (MDN);
the best configuration is then retrained on all the training data.

The sampler is Optuna's ``GPSampler``: a Gaussian-process surrogate with log expected
improvement (qLogEI over the trials still running on other workers), the closest Optuna has
to the paper's GP-based 'expected-improvement-plus'; its first ``STARTUP_TRIALS`` trials are
random. The study lives in Optuna's RDB storage (an SQLite file by default, or any
SQLAlchemy URL such as postgresql:// or mysql://), so workers on several machines can share
one study: each asks for trials until the study holds ``trials`` of them in all, a trial that
raises or returns NaN is recorded as failed, and the study remembers the kind, quantity,
split and data fingerprint so that a worker with other data or settings is refused.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import socket
import time
import warnings
from dataclasses import dataclass

import numpy as np
import optuna
from optuna.trial import TrialState
from tactile_common.atomic_file import write_atomically
from tqdm import tqdm

from .gp import KERNELS, GPConfig, train_gp
from .training import TrainConfig, train_model, validation_loss

KINDS = ('mdn', 'nn', 'gp')
DEFAULT_TRIALS = 40
VALIDATION_FRACTION = 0.2
STARTUP_TRIALS = 10
#: The paper's neural search space (Methods): dropout 0-0.5 and L2 0.1-10 (log) from the
#: text; layer and unit ranges are this project's (the paper's Table 1 is not in the text).
HIDDEN_LAYERS = (1, 4)
UNITS = (16, 512)
DROPOUT = (0.0, 0.5)
L2 = (0.1, 10.0)
#: GP: kernel type and length scale (standardised input units, see gp.GPConfig).
LENGTHSCALE = (1.0, 300.0)
#: The study attribute that records its problem (StudySpec.settings), so that every worker
#: on it optimises the same one.
_PROBLEM = 'problem'


class OptimizeError(RuntimeError):
    """The study cannot be opened, does not match this run, or has no completed trial."""


def logmod(value: float) -> float:
    """The paper's loss transform sign(x) log(1 + |x|) (monotonic: same optimum)."""
    return math.copysign(math.log1p(abs(value)), value)


def suggest(trial: optuna.Trial, kind: str) -> dict:
    """The hyperparameters of one trial, from the search space of ``kind``."""
    if kind == 'gp':
        return {
            'kernel': trial.suggest_categorical('kernel', KERNELS),
            'lengthscale': trial.suggest_float('lengthscale', *LENGTHSCALE, log=True),
        }
    if kind in ('mdn', 'nn'):
        return {
            'hidden_layers': trial.suggest_int('hidden_layers', *HIDDEN_LAYERS),
            'units': trial.suggest_int('units', *UNITS, log=True),
            'dropout': trial.suggest_float('dropout', *DROPOUT),
            'l2': trial.suggest_float('l2', *L2, log=True),
        }
    raise OptimizeError(f'unknown kind {kind!r}; choose one of {", ".join(KINDS)}')


def check_base(kind: str, base: dict) -> None:
    """OptimizeError unless ``base`` holds only valid, not searched settings of ``kind``."""
    probe = optuna.trial.FixedTrial(
        {'kernel': KERNELS[0], 'lengthscale': 1.0, 'hidden_layers': 1, 'units': 16}
        | {'dropout': 0.0, 'l2': 1.0}
    )
    searched = sorted(set(suggest(probe, kind)) & set(base) | ({'kind'} & set(base)))
    if searched:
        raise OptimizeError(f'{", ".join(searched)}: chosen by the optimisation, not fixed')
    try:
        if kind == 'gp':
            GPConfig.from_dict(base)
        else:
            TrainConfig.from_dict({**base, 'kind': kind})
    except ValueError as exc:
        raise OptimizeError(f'bad fixed setting for {kind}: {exc}') from exc


def train(kind: str, params: dict, base: dict, x, y, quantity: str, progress: bool = False):
    """Train ``kind`` with ``base`` settings overridden by ``params``: (model, history)."""
    settings = {**base, **params}
    if kind == 'gp':
        return train_gp(GPConfig.from_dict(settings), x, y, quantity, progress=progress)
    return train_model(
        TrainConfig.from_dict({**settings, 'kind': kind}), x, y, quantity, progress=progress
    )


def storage_url(spec: str) -> str:
    """An RDB URL as given, or a file path as an SQLite URL."""
    if '://' in spec:
        return spec
    return 'sqlite:///' + os.path.abspath(os.path.expanduser(spec))


def open_storage(spec: str, attempts: int = 4) -> optuna.storages.RDBStorage:
    """Optuna RDB storage with heartbeats (a dead worker's trial is failed after 3 min).

    Workers that start together race to create the schema; the loser's error ("table ...
    already exists") goes away on a retry, so opening is tried ``attempts`` times.
    """
    url = storage_url(spec)
    if url.startswith('sqlite'):
        engine_kwargs = {'connect_args': {'timeout': 60}}  # wait on other workers' locks
    else:
        engine_kwargs = {'pool_pre_ping': True}
    for attempt in range(1, attempts):
        try:
            return _rdb_storage(url, engine_kwargs)
        except Exception:  # SQLAlchemy raises many kinds: driver, refused, auth, the race
            time.sleep(0.5 * attempt)
    try:
        return _rdb_storage(url, engine_kwargs)
    except Exception as exc:
        raise OptimizeError(f'cannot open the Optuna storage {redacted_url(url)}: {exc}') from exc


def _rdb_storage(url: str, engine_kwargs: dict) -> optuna.storages.RDBStorage:
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', optuna.exceptions.ExperimentalWarning)
        return optuna.storages.RDBStorage(
            url, engine_kwargs=engine_kwargs, heartbeat_interval=30, grace_period=180
        )


def redacted_url(url: str) -> str:
    """The URL with its password masked, for messages and result files."""
    try:
        from sqlalchemy.engine import make_url

        return make_url(url).render_as_string(hide_password=True)
    except Exception:
        return url.split('@')[-1]


def data_fingerprint(x, y) -> str:
    """SHA-256 of the inputs and labels, so every worker provably uses the same data."""
    digest = hashlib.sha256()
    digest.update(np.ascontiguousarray(x, dtype=np.float32).tobytes())
    digest.update(np.ascontiguousarray(y, dtype=np.float64).tobytes())
    return digest.hexdigest()


def split_rows(n: int, fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(fit rows, validation rows): a seeded permutation, ``fraction`` held out."""
    n_val = int(round(n * fraction))
    if n_val < 2 or n - n_val < 2:
        raise OptimizeError(f'cannot hold out {fraction:.0%} of {n} rows for validation')
    order = np.random.default_rng(seed).permutation(n)
    return order[n_val:], order[:n_val]


def make_sampler(seed: int | None = None) -> optuna.samplers.BaseSampler:
    return optuna.samplers.GPSampler(
        seed=seed, n_startup_trials=STARTUP_TRIALS, warn_independent_sampling=False
    )


@dataclass
class StudySpec:
    """What one study optimises; every worker on the study must agree on it."""

    kind: str
    quantity: str
    storage: str
    study_name: str
    trials: int = DEFAULT_TRIALS
    split_seed: int = 0
    validation_fraction: float = VALIDATION_FRACTION
    base: dict | None = None  # settings not searched (TrainConfig or GPConfig fields)

    def settings(self, x, y) -> dict:
        return {
            'kind': self.kind,
            'quantity': self.quantity,
            'validation_fraction': self.validation_fraction,
            'split_seed': self.split_seed,
            'n_rows': int(len(y)),
            'data_sha256': data_fingerprint(x, y),
            'base': dict(self.base or {}),
        }


def open_study(spec: StudySpec, x, y, sampler_seed: int | None = None) -> optuna.Study:
    """Create the study or join it; OptimizeError if it was made for other data or settings."""
    if spec.kind not in KINDS:
        raise OptimizeError(f'unknown kind {spec.kind!r}; choose one of {", ".join(KINDS)}')
    check_base(spec.kind, dict(spec.base or {}))
    study = optuna.create_study(
        storage=open_storage(spec.storage),
        study_name=spec.study_name,
        direction='minimize',
        sampler=make_sampler(sampler_seed),
        load_if_exists=True,
    )
    wanted = spec.settings(x, y)
    if _PROBLEM not in study.user_attrs:
        # One attribute, one write: a worker joining meanwhile sees all of it or none. Of two
        # first workers writing at once, the one whose write lost sees it on reading back.
        study.set_user_attr(_PROBLEM, wanted)
    recorded = study.user_attrs[_PROBLEM]
    mismatched = [k for k in wanted if recorded.get(k) != wanted[k]]
    if mismatched:
        details = '; '.join(
            f'{k}: study {recorded.get(k)!r}, this run {wanted[k]!r}' for k in mismatched
        )
        raise OptimizeError(f'study {spec.study_name!r} was made for another problem ({details})')
    return study


#: Trials that count toward the study's total; a WAITING (enqueued) one is still to be run.
_TAKEN = (TrialState.COMPLETE, TrialState.FAIL, TrialState.PRUNED, TrialState.RUNNING)


def _count(study: optuna.Study, states=None) -> int:
    return len(study.get_trials(deepcopy=False, states=states))


def run_trials(
    spec: StudySpec, x, y, sampler_seed: int | None = None, progress: bool = True
) -> optuna.Study:
    """Run trials of the study until it holds ``spec.trials`` (this and other workers' together).

    Running trials count, enqueued (waiting) ones are run first. A trial that raises or
    scores NaN is recorded as failed and the worker goes on.
    """
    x = np.asarray(x, dtype=np.float32)
    y = np.asarray(y, dtype=np.float64)
    study = open_study(spec, x, y, sampler_seed)
    fit_rows, val_rows = split_rows(len(y), spec.validation_fraction, spec.split_seed)
    base = dict(spec.base or {})

    def objective(trial: optuna.Trial) -> float:
        if trial.number >= spec.trials:
            # Another worker took the last trial between our count and this ask.
            trial.set_user_attr('surplus', True)
            raise optuna.TrialPruned(f'the study already has {spec.trials} trials')
        trial.set_user_attr('worker', f'{socket.gethostname()}:{os.getpid()}')
        params = suggest(trial, spec.kind)
        model, history = train(spec.kind, params, base, x[fit_rows], y[fit_rows], spec.quantity)
        loss = validation_loss(model, x[val_rows], y[val_rows])
        trial.set_user_attr('validation_loss', loss)
        trial.set_user_attr('train_seconds', float(history.get('seconds', math.nan)))
        return logmod(loss)

    finished = (TrialState.COMPLETE, TrialState.FAIL)
    bar = tqdm(
        total=spec.trials,
        initial=min(_count(study, finished), spec.trials),
        desc=f'optimise {spec.kind} {spec.quantity}',
        unit='trial',
        disable=not progress,
    )
    verbosity = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        while _count(study, _TAKEN) < spec.trials:
            study.optimize(objective, n_trials=1, catch=(Exception,))
            bar.n = min(_count(study, finished), spec.trials)
            best = _best_or_none(study)
            bar.set_postfix(best=f'{best.value:.4g}' if best else '-', refresh=False)
            bar.refresh()
    finally:
        optuna.logging.set_verbosity(verbosity)
        bar.close()
    _wait_for_running_trials(study)
    return study


def _wait_for_running_trials(study: optuna.Study, poll_s: float = 0.5) -> None:
    """Wait until no trial of the study runs, so that every worker summarises (and retrains)
    the whole study's best, not the best before another worker's last trial ended.

    A dead worker's trial is failed once its heartbeat is older than the grace period.
    """
    running = _count(study, (TrialState.RUNNING,))
    if running:
        print(f'optimize: waiting for {running} trial(s) still running on other workers')
    while running:
        time.sleep(poll_s)
        with warnings.catch_warnings():
            warnings.simplefilter('ignore', optuna.exceptions.ExperimentalWarning)
            optuna.storages.fail_stale_trials(study)
        running = _count(study, (TrialState.RUNNING,))


def _best_or_none(study: optuna.Study):
    try:
        return study.best_trial
    except ValueError:
        return None


def summary(study: optuna.Study) -> dict:
    """The study's outcome as plain values: best trial, its params and losses, trial counts."""
    best = _best_or_none(study)
    if best is None:
        raise OptimizeError(f'study {study.study_name!r} has no completed trial')
    attrs = study.user_attrs.get(_PROBLEM, {})
    counts = {state.name.lower(): _count(study, (state,)) for state in TrialState}
    return {
        'study': study.study_name,
        'kind': attrs.get('kind'),
        'quantity': attrs.get('quantity'),
        'sampler': 'optuna GPSampler (log expected improvement)',
        'best_trial': best.number,
        'best_objective_logmod': best.value,
        'best_validation_loss': best.user_attrs.get('validation_loss'),
        'params': dict(best.params),
        'base': attrs.get('base', {}),
        'config': {**attrs.get('base', {}), **best.params, 'kind': attrs.get('kind')},
        'validation_fraction': attrs.get('validation_fraction'),
        'split_seed': attrs.get('split_seed'),
        'n_rows': attrs.get('n_rows'),
        'data_sha256': attrs.get('data_sha256'),
        'trials': counts,
    }


def retrain_best(study: optuna.Study, x, y, progress: bool = True):
    """The best configuration trained on all of ``x``, ``y``: (model, history, summary)."""
    result = summary(study)
    model, history = train(
        result['kind'], result['params'], result['base'], x, y, result['quantity'], progress
    )
    return model, history, result


def write_json_atomic(path, values: dict) -> None:
    """Write ``values`` as JSON so that an interruption never leaves half a file."""
    path = os.fspath(path)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    write_atomically(path, (json.dumps(values, indent=2, sort_keys=True) + '\n').encode())

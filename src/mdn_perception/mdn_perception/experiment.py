"""The paper's aliasing experiment on tap data sets: ROS-free core of ``experiment``.

Per quantity (position, orientation, curvature) and model (GP, NN, MDN5), hyperparameters
come from Bayesian optimisation on each training set (aliasing: every tap; no-aliasing: the
paper's subset for the quantity), then ``runs`` models are trained with different seeds and
evaluated on the matching test set, and the aliasing-trained ones also on the no-aliasing
test set (Table 2 of the paper). The aliasing-trained models on the aliasing test set also
give the uncertainty scores: ROC AUC of entropy and std for flagging the aliased taps (those
outside the quantity's no-aliasing subset), the sequential-decision curve (RMS and rejection
against an entropy threshold), the rejection that reaches the goals' RMS, NLL and interval
coverage. Everything is in the paper's units (mm, deg, LROC).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np
from tactile_common.dataset import Dataset
from tqdm import tqdm

from . import data as quantities
from . import evaluation as ev
from .mixture import difference

QUANTITY_NAMES = ('position', 'orientation', 'curvature')
KINDS = ('gp', 'nn', 'mdn')
KIND_LABELS = {'gp': 'GP', 'nn': 'NN', 'mdn': 'MDN5'}
TRAIN_SETS = ('no_aliasing', 'aliasing')
#: (training set, test set) pairs, in the column order of the paper's Table 2.
EVALUATIONS = (
    ('no_aliasing', 'no_aliasing'),
    ('aliasing', 'aliasing'),
    ('aliasing', 'no_aliasing'),
)
#: Training-history entries kept per run (neural: epochs; MDN: its calibrated sigma factor;
#: GP: inner optimiser steps).
HISTORY_KEYS = ('epochs_run', 'best_epoch', 'stopped_early', 'inner_steps', 'sigma_scale')
REJECTION_FRACTIONS = (0.1, 0.2, 0.3, 0.35, 0.4, 0.5)
#: The goals' RMS targets: (score on which the target is set, target, most rejection allowed).
RMS_TARGETS = {
    'position': ('mode', 0.7, 0.35),
    'orientation': ('mode_wrap', 3.0, 0.40),
}


@dataclass
class Split:
    """Taps of one set for one quantity: inputs (px), truth (paper unit) and tap labels."""

    x: np.ndarray
    y: np.ndarray
    stimulus: np.ndarray
    aliased: np.ndarray  # bool: outside the quantity's no-aliasing subset

    def __len__(self) -> int:
        return int(self.y.shape[0])

    def subset(self, mask) -> Split:
        return Split(self.x[mask], self.y[mask], self.stimulus[mask], self.aliased[mask])


def build_sets(dataset: Dataset, quantity: str) -> dict[str, Split]:
    """The aliasing set (every tap) and the quantity's no-aliasing subset, as the paper."""
    column = quantities.quantity(quantity).column
    clean = quantities.no_aliasing_mask(dataset, quantity)
    everything = Split(
        dataset.displacement.astype(np.float32),
        getattr(dataset, column).astype(np.float64),
        np.asarray(dataset.stimulus, dtype=int),
        ~clean,
    )
    return {
        'aliasing': everything.subset(quantities.aliasing_mask(dataset, quantity)),
        'no_aliasing': everything.subset(clean),
    }


@dataclass
class Predictions:
    """One model's predictions on one test set (paper units), for scores and figures."""

    truth: np.ndarray
    mode: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    entropy: np.ndarray
    stimulus: np.ndarray
    aliased: np.ndarray

    @classmethod
    def of(cls, mixture, split: Split) -> Predictions:
        return cls(
            split.y,
            np.asarray(mixture.mode(), dtype=float),
            np.asarray(mixture.mean(), dtype=float),
            np.asarray(mixture.std(), dtype=float),
            np.asarray(mixture.entropy(), dtype=float),
            split.stimulus,
            split.aliased,
        )


def uncertainty_scores(quantity: str, predictions: Predictions) -> dict:
    """Scores of the uncertainty of a model trained and tested on aliasing data."""
    period = quantities.quantity(quantity).period
    scores = {
        'auc_entropy': ev.roc_auc(predictions.entropy, predictions.aliased),
        'auc_std': ev.roc_auc(predictions.std, predictions.aliased),
    }
    point_errors = {'mode': difference(predictions.mode, predictions.truth)}
    if period is not None:
        point_errors['mode_wrap'] = difference(predictions.mode, predictions.truth, period)
    for name, error in point_errors.items():
        scores[f'rms_{name}_after_rejecting'] = {
            f'{fraction:g}': ev.rms_after_rejecting(error, predictions.entropy, fraction)
            for fraction in REJECTION_FRACTIONS
        }
        scores[f'rms_{name}_per_stimulus'] = ev.rms_by_group(error, predictions.stimulus)
    if quantity in RMS_TARGETS:
        name, target, _ = RMS_TARGETS[quantity]
        found = ev.rejection_for_target(point_errors[name], predictions.entropy, target)
        scores['target'] = {'error': name, **found.as_dict()}
        keep = predictions.entropy <= np.quantile(predictions.entropy, 0.6)
        scores[f'rms_{name}_per_stimulus_after_rejecting_0.4'] = ev.rms_by_group(
            point_errors[name][keep], predictions.stimulus[keep]
        )
    return scores


def accuracy_scores(quantity: str, mixture, split: Split) -> dict:
    """RMS (mode, mean; orientation also wrap-aware), NLL and interval coverage."""
    return ev.score_mixture(mixture, split.y, wrap_period=quantities.quantity(quantity).period)


@dataclass
class ExperimentConfig:
    """What to run. ``trials`` BO trials per (quantity, model, training set)."""

    runs: int = 10
    trials: int = 40
    quantities: tuple = QUANTITY_NAMES
    kinds: tuple = KINDS
    seed: int = 0
    storage: str | None = None
    study_prefix: str = 'experiment'
    quick: bool = False
    progress: bool = True
    overrides: dict = field(default_factory=dict)  # training settings forced on every model


@dataclass
class Outcome:
    """Everything one experiment produced: per-run scores, and run 0's predictions."""

    runs: list = field(default_factory=list)  # one dict per (quantity, kind, set, run)
    hyperparameters: dict = field(default_factory=dict)  # (quantity, kind, set) -> dict
    predictions: dict = field(default_factory=dict)  # (quantity, kind, train, test) -> Predictions


def _timed_predict(model, x) -> tuple:
    start = time.perf_counter()
    mixture = model.predict(x)
    return mixture, time.perf_counter() - start


def run_experiment(config: ExperimentConfig, train: Dataset, test: Dataset, learner) -> Outcome:
    """Tune, train and evaluate every (quantity, model, training set), ``config.runs`` times.

    ``learner`` supplies ``tune(kind, quantity, x, y, study_name) -> (params, info)`` and
    ``fit(kind, quantity, params, x, y, seed) -> (TrainedModel, history)``
    (experiment_learner.Learner).
    """
    outcome = Outcome()
    units = [(q, k, s) for q in config.quantities for k in config.kinds for s in TRAIN_SETS]
    bar = tqdm(units, desc='experiment', unit='model', disable=not config.progress)
    for quantity, kind, train_set in bar:
        train_sets, test_sets = build_sets(train, quantity), build_sets(test, quantity)
        training = train_sets[train_set]
        bar.set_postfix_str(f'{quantity} {KIND_LABELS[kind]} {train_set}: tuning')
        study = f'{config.study_prefix}-{quantity}-{kind}-{train_set}'
        params, info = learner.tune(kind, quantity, training.x, training.y, study)
        outcome.hyperparameters[(quantity, kind, train_set)] = {'params': params, **info}
        for run in range(config.runs):
            bar.set_postfix_str(f'{quantity} {KIND_LABELS[kind]} {train_set}: run {run}')
            start = time.perf_counter()
            seed = config.seed + run
            model, history = learner.fit(kind, quantity, params, training.x, training.y, seed)
            record = {
                'quantity': quantity,
                'kind': kind,
                'train_set': train_set,
                'run': run,
                'seed': seed,
                'n_train': len(training),
                'train_s': time.perf_counter() - start,
                'history': {k: history[k] for k in HISTORY_KEYS if k in history},
                'tests': {},
            }
            for sets in EVALUATIONS:
                if sets[0] != train_set:
                    continue
                split = test_sets[sets[1]]
                mixture, predict_s = _timed_predict(model, split.x)
                scores = accuracy_scores(quantity, mixture, split)
                scores.update(n_test=len(split), predict_s=predict_s)
                predictions = Predictions.of(mixture, split)
                if sets == ('aliasing', 'aliasing'):
                    scores.update(uncertainty_scores(quantity, predictions))
                record['tests'][sets[1]] = scores
                if run == 0:
                    outcome.predictions[(quantity, kind, *sets)] = predictions
            outcome.runs.append(record)
    return outcome


def _mean_std(values) -> dict:
    values = np.asarray([v for v in values if v is not None], dtype=float)
    if values.size == 0:
        return {'mean': None, 'std': None, 'n': 0}
    return {'mean': float(np.mean(values)), 'std': float(np.std(values)), 'n': int(values.size)}


def _records(outcome: Outcome, quantity: str, kind: str, train_set: str) -> list:
    return [
        r
        for r in outcome.runs
        if (r['quantity'], r['kind'], r['train_set']) == (quantity, kind, train_set)
    ]


def summarise(outcome: Outcome) -> dict:
    """Mean and std over runs of every scalar score, per (quantity, kind, train, test)."""
    summary = {}
    keys = dict.fromkeys((r['quantity'], r['kind'], r['train_set']) for r in outcome.runs)
    for quantity, kind, train_set in keys:
        records = _records(outcome, quantity, kind, train_set)
        entry = summary.setdefault(quantity, {}).setdefault(kind, {})
        entry[f'train_s_{train_set}'] = _mean_std(r['train_s'] for r in records)
        histories = [r.get('history', {}) for r in records]
        scales = [h['sigma_scale'] for h in histories if 'sigma_scale' in h]
        if scales:
            entry[f'sigma_scale_{train_set}'] = _mean_std(scales)
        for test_set in records[0]['tests']:
            scores = [r['tests'][test_set] for r in records]
            flat = {}
            for name in scores[0]:
                _flatten(name, [s.get(name) for s in scores], flat)
            entry[f'{train_set}->{test_set}'] = flat
    return summary


def _flatten(name: str, values: list, out: dict) -> None:
    """Mean/std of numbers; nested dicts of numbers by joined key; the rest left out.

    A key missing from some runs' dicts (e.g. a stimulus with no accepted tap) counts as nan.
    """
    present = [v for v in values if v is not None]
    if not present:
        return
    first = present[0]
    if isinstance(first, dict):
        keys = dict.fromkeys(k for v in present for k in v)
        for key in keys:
            _flatten(f'{name}.{key}', [None if v is None else v.get(key) for v in values], out)
    elif isinstance(first, bool):
        out[name] = {'fraction_true': float(np.mean([bool(v) for v in values])), 'n': len(values)}
    elif isinstance(first, int | float):
        finite = [v for v in values if v is not None and np.isfinite(v)]
        out[name] = _mean_std(finite)
        out[name]['n_nan'] = len(values) - len(finite)


def settings_dict(params) -> dict:
    """Hyperparameters as a JSON-ready dict (a dataclass or a mapping)."""
    if dataclasses.is_dataclass(params):
        return dataclasses.asdict(params)
    return dict(params)

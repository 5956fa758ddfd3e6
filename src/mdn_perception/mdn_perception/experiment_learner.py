"""How the experiment tunes and trains one model: Bayesian optimisation (optimize.py), then
training with the best hyperparameters (training.py for NN and MDN5, gp.py for the GP).

ROS-free. ``Learner.tune`` and ``Learner.fit`` are what experiment.run_experiment calls.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import optuna

from . import optimize
from .gp import GPConfig
from .training import TrainConfig

#: Every study's first trial is the default configuration (2 x 256 units, the GP's default
#: kernel), so a short search never ends worse than the untuned defaults.
DEFAULT_PARAMS = {
    'gp': {'kernel': GPConfig().kernel, 'lengthscale': GPConfig().lengthscale},
    'nn': {k: getattr(TrainConfig(), k) for k in ('hidden_layers', 'units', 'dropout', 'l2')},
}
DEFAULT_PARAMS['mdn'] = DEFAULT_PARAMS['nn']


@dataclass
class LearnerSettings:
    """Budgets: BO trials per study, most epochs per training and per BO trial, patience,
    the GP's active-set size, and the Optuna storage URL (None: in memory)."""

    trials: int = 40
    epochs: int = 2000
    trial_epochs: int = 2000
    patience: int = 30
    inducing_points: int = 2000
    storage: str | None = None
    progress: bool = True

    @classmethod
    def quick(cls) -> LearnerSettings:
        """Minutes, not hours: 2 trials of 8 epochs, trainings of at most 20 epochs."""
        return cls(trials=2, epochs=20, trial_epochs=8, patience=5, inducing_points=300)


class Learner:
    """Tunes and trains GP, NN and MDN5 models under ``LearnerSettings``."""

    def __init__(self, settings: LearnerSettings):
        if settings.storage is None:
            raise ValueError('Learner needs an Optuna storage (an SQLite path or an RDB URL)')
        self.settings = settings
        optuna.logging.set_verbosity(optuna.logging.WARNING)

    def _base(self, kind: str, epochs: int) -> dict:
        """Settings BO does not search: the budgets."""
        if kind == 'gp':
            return {'inducing_points': self.settings.inducing_points}
        return {'epochs': epochs, 'patience': self.settings.patience}

    def tune(self, kind: str, quantity: str, x, y, study_name: str) -> tuple[dict, dict]:
        """Best hyperparameters by BO on an 80/20 split (``trials`` 0: the defaults).

        A new study of two or more trials gets the defaults as its first trial (enqueued;
        run_trials counts a waiting trial, so a one-trial study would never run it).
        """
        if self.settings.trials == 0:
            return {}, {'study': None, 'note': 'no BO: default hyperparameters'}
        spec = optimize.StudySpec(
            kind=kind,
            quantity=quantity,
            storage=self.settings.storage,
            study_name=study_name,
            trials=self.settings.trials,
            base=self._base(kind, self.settings.trial_epochs),
        )
        with warnings.catch_warnings():
            warnings.simplefilter('ignore', optuna.exceptions.ExperimentalWarning)
            study = optimize.open_study(spec, x, y)
            if not study.trials and self.settings.trials > 1:
                study.enqueue_trial(DEFAULT_PARAMS[kind])
            study = optimize.run_trials(spec, x, y, progress=self.settings.progress)
        result = optimize.summary(study)
        return dict(result.pop('params')), result

    def fit(self, kind: str, quantity: str, params: dict, x, y, seed: int):
        """One model trained on all of ``x``, ``y`` with ``params`` and the run's seed:
        (TrainedModel, training history)."""
        base = {**self._base(kind, self.settings.epochs), 'seed': seed}
        return optimize.train(kind, params, base, x, y, quantity)

"""optimize: Bayesian optimisation of one model's hyperparameters, shared through Optuna storage.

    ros2 run mdn_perception optimize --data train.h5 --quantity position --kind mdn \\
        [--storage optuna.db | URL] [--study NAME] [--trials 40] [--out model.pt]

Run the same command on several machines with one ``--storage`` URL (PostgreSQL, MySQL)
and ``--study`` name: they share the study's trials up to ``--trials`` in all. With
``--out`` the best configuration is retrained on all the data and saved, and its
parameters are written as JSON (``--params-out``, default ``--out`` with ``.json``).
``--trials 0`` (or a study that already has its trials) only retrains and saves.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import torch
from tactile_common.dataset import DatasetError

from .data import QUANTITIES, SUBSETS, load_xy, quantity
from .model_file import ModelFileError, save_model
from .optimize import (
    DEFAULT_TRIALS,
    KINDS,
    OptimizeError,
    StudySpec,
    redacted_url,
    retrain_best,
    run_trials,
    storage_url,
    summary,
    write_json_atomic,
)


def _non_negative_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f'must be >= 0, got {text}')
    return value


def _setting(text: str) -> tuple[str, object]:
    key, sep, raw = text.partition('=')
    if not sep or not key:
        raise argparse.ArgumentTypeError(f'expected KEY=VALUE, got {text!r}')
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    return key.strip(), value


def add_study_arguments(parser: argparse.ArgumentParser, fixed_settings: bool = True) -> None:
    """The study options shared by ``optimize`` and ``train --optimize``.

    ``fixed_settings`` adds ``--set KEY=VALUE`` (``train`` has its own hyperparameter flags).
    """
    group = parser.add_argument_group('Bayesian optimisation (Optuna)')
    group.add_argument(
        '--storage',
        default='optuna.db',
        help='Optuna storage: an SQLite file path (default optuna.db) or an RDB URL '
        '(postgresql://user:pass@host/db, mysql+pymysql://...) shared by several machines',
    )
    group.add_argument('--study', default=None, help='study name (default KIND-QUANTITY-SUBSET)')
    group.add_argument(
        '--trials',
        type=_non_negative_int,
        default=DEFAULT_TRIALS,
        help=f'trials in the whole study, all workers together (default {DEFAULT_TRIALS})',
    )
    group.add_argument(
        '--split-seed',
        type=int,
        default=0,
        help='seed of the 80/20 split every trial uses (default 0; recorded in the study)',
    )
    group.add_argument(
        '--sampler-seed',
        type=int,
        default=None,
        help="seed of this worker's sampler (default: random, so workers differ)",
    )
    if fixed_settings:
        group.add_argument(
            '--set',
            dest='settings',
            type=_setting,
            action='append',
            default=[],
            metavar='KEY=VALUE',
            help='a fixed, not searched setting: a TrainConfig field (e.g. epochs=200) or, '
            'for the GP, a GPConfig field (e.g. inducing_points=1000); repeatable',
        )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='ros2 run mdn_perception optimize',
        description="Bayesian optimisation of a model's hyperparameters (Optuna GPSampler, "
        'logmod validation loss on an 80/20 split), then the best retrained on all data.',
    )
    parser.add_argument('--data', required=True, help='training data set (HDF5)')
    parser.add_argument('--quantity', required=True, choices=tuple(QUANTITIES))
    parser.add_argument('--kind', default='mdn', choices=KINDS, help='model kind (default mdn)')
    parser.add_argument(
        '--subset',
        default='aliasing',
        choices=SUBSETS,
        help="all taps (aliasing, default) or the paper's no-aliasing subset",
    )
    add_study_arguments(parser)
    parser.add_argument('--out', default=None, help='model file of the retrained best')
    parser.add_argument(
        '--params-out',
        default=None,
        help='best parameters as JSON (default: --out with .json; train --config reads it)',
    )
    parser.add_argument(
        '--threads', type=int, default=1, help='torch CPU threads (default 1; 2-core machines)'
    )
    parser.add_argument('--quiet', action='store_true', help='no progress bars')
    return parser


def params_path(args) -> str | None:
    """Where the best parameters go: --params-out, else next to --out, else nowhere."""
    if getattr(args, 'params_out', None):
        return args.params_out
    if args.out:
        return os.path.splitext(args.out)[0] + '.json'
    return None


def print_summary(result: dict) -> None:
    unit = quantity(result['quantity']).unit
    loss_unit = 'nats' if result['kind'] == 'mdn' else f'{unit}^2'
    counts = result['trials']
    params = ', '.join(
        f'{k}={v:.4g}' if isinstance(v, float) else f'{k}={v}' for k, v in result['params'].items()
    )
    print(
        f"optimize: study {result['study']}: {counts['complete']} complete, "
        f"{counts['fail']} failed; best trial {result['best_trial']}: {params}; "
        f"validation loss {result['best_validation_loss']:.4g} {loss_unit} "
        f"(logmod {result['best_objective_logmod']:.4g})"
    )


def optimise_and_save(args, kind: str, base: dict, x, y, progress: bool = True) -> dict:
    """This worker's trials, then (with ``args.out``) the best retrained on all data and saved.

    ``args`` carries the study options (``add_study_arguments``), ``quantity``, ``subset``
    and ``out``. The summary (also written as JSON, see ``params_path``) holds the best
    ``params``, the fixed ``base`` settings and their merge ``config``, which
    ``train --config`` reads.
    """
    spec = StudySpec(
        kind=kind,
        quantity=args.quantity,
        storage=args.storage,
        study_name=args.study or f'{kind}-{args.quantity}-{args.subset}',
        trials=args.trials,
        split_seed=args.split_seed,
        base=base,
    )
    study = run_trials(spec, x, y, sampler_seed=args.sampler_seed, progress=progress)
    result = summary(study)
    result['storage'] = redacted_url(storage_url(spec.storage))
    print_summary(result)
    if args.out:
        model, history, _ = retrain_best(study, x, y, progress=progress)
        save_model(model, args.out)
        result['model'] = os.fspath(args.out)
        result['retrain_seconds'] = float(history['seconds'])
        print(f'optimize: best configuration retrained on {len(y)} taps -> {args.out}')
    json_path = params_path(args)
    if json_path:
        write_json_atomic(json_path, result)
        print(f'optimize: best parameters -> {json_path}')
    return result


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    torch.set_num_threads(max(1, args.threads))
    try:
        x, y = load_xy(args.data, args.quantity, args.subset)
        optimise_and_save(args, args.kind, dict(args.settings), x, y, progress=not args.quiet)
    except (DatasetError, OptimizeError, ModelFileError, ValueError, OSError) as exc:
        print(f'optimize: error: {exc}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(
            'optimize: interrupted; the study keeps its finished trials, run it again to go on',
            file=sys.stderr,
        )
        return 130
    return 0


if __name__ == '__main__':
    sys.exit(main())

"""experiment: the paper's aliasing experiment on tap data sets, with every number written out.

    ros2 run mdn_perception experiment --train TRAIN.h5 --test TEST.h5 --runs 10 \\
        --out results/NAME/ [--quick] [--trials N] [--storage URL --study-prefix P]

Per quantity (position, orientation, curvature) and model (GP, NN, MDN5): Bayesian
optimisation of the hyperparameters on the aliasing and on the no-aliasing training set
(an Optuna study each, ``--trials`` trials; with ``--storage`` a study that already holds
trials is continued up to that count, so a second run or several machines share the work),
then ``--runs`` trainings with seeds seed..seed+runs-1, evaluated on the matching test set, the
aliasing-trained ones also on the no-aliasing test set. ``--quick`` shortens everything
(few trials and epochs, one run) so it finishes in minutes.

Writes into a temporary folder beside ``--out`` and renames it to ``--out`` only when
everything is written, so ``--out`` is never half a result:

  README.md             what was run, the Table 2 equivalent, uncertainty scores, the goals
  table.csv             RMS test error (mean, std over runs) per quantity, model and set
  results.json          every number: per-run scores, summaries, curves, timings, goals
  hyperparameters/      the best hyperparameters per quantity, model and training set (JSON)
  *.png                 predictions vs truth, decision curves, uncertainty histograms
  studies.db            the Optuna studies (SQLite), unless --storage names other storage
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import shutil
import sys
import tempfile
import time

import numpy as np
import torch
from tactile_common.dataset import DatasetError, load_dataset

from . import experiment as ex
from . import experiment_figures as figures
from . import experiment_report as report
from .evaluation import rejection_curve
from .experiment_learner import Learner, LearnerSettings
from .mixture import difference
from .optimize import OptimizeError

#: The Optuna studies' SQLite file in the results folder when no --storage is given.
STUDIES_FILE = 'studies.db'


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='experiment',
        description="Run the paper's aliasing experiment (GP, NN, MDN5) on tap data sets.",
    )
    parser.add_argument('--train', required=True, help='training data set (HDF5)')
    parser.add_argument('--test', required=True, help='test data set (HDF5)')
    parser.add_argument('--out', required=True, help='results folder to create, e.g. results/NAME')
    parser.add_argument('--runs', type=_positive_int, help='trainings per model (default 10)')
    parser.add_argument(
        '--trials', type=_non_negative_int, help='BO trials per study (default 40; 0: defaults)'
    )
    parser.add_argument(
        '--quick', action='store_true', help='few trials and epochs, 1 run: minutes, not hours'
    )
    parser.add_argument('--storage', help='Optuna storage URL (sqlite:///F.db, postgresql://...)')
    parser.add_argument(
        '--study-prefix', default='experiment', help='study names: PREFIX-QUANTITY-MODEL-SET'
    )
    parser.add_argument(
        '--quantities',
        default=','.join(ex.QUANTITY_NAMES),
        type=lambda text: _choices(text, ex.QUANTITY_NAMES),
        help='comma-separated subset of position,orientation,curvature',
    )
    parser.add_argument(
        '--models',
        default=','.join(ex.KINDS),
        type=lambda text: _choices(text, ex.KINDS),
        help='comma-separated subset of gp,nn,mdn',
    )
    parser.add_argument('--seed', type=int, default=0, help='seed of the first run (default 0)')
    parser.add_argument('--epochs', type=_positive_int, help='most training epochs per model')
    parser.add_argument('--trial-epochs', type=_positive_int, help='most epochs per BO trial')
    parser.add_argument('--patience', type=_positive_int, help='early-stopping patience')
    parser.add_argument('--inducing-points', type=_positive_int, help="GP's active-set size")
    parser.add_argument(
        '--threads', type=_positive_int, default=2, help='torch threads (default 2)'
    )
    parser.add_argument('--overwrite', action='store_true', help='replace an existing --out')
    parser.add_argument('--no-progress', action='store_true', help='no progress bars')
    return parser


def _positive_int(text: str) -> int:
    value = int(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f'must be a positive integer, got {text}')
    return value


def _non_negative_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f'must be >= 0, got {text}')
    return value


def _choices(text: str, allowed: tuple) -> tuple:
    chosen = tuple(part.strip() for part in text.split(',') if part.strip())
    unknown = [part for part in chosen if part not in allowed]
    if unknown or not chosen:
        raise argparse.ArgumentTypeError(f'choose from {",".join(allowed)}; got {text!r}')
    return tuple(part for part in allowed if part in chosen)


def settings_from(args, default_storage: str) -> tuple[ex.ExperimentConfig, LearnerSettings]:
    """The experiment and learner settings the arguments ask for (``--quick`` defaults);
    without ``--storage`` the studies go to ``default_storage`` (an SQLite file)."""
    quick = LearnerSettings.quick() if args.quick else LearnerSettings()
    learner = LearnerSettings(
        trials=quick.trials if args.trials is None else args.trials,
        epochs=args.epochs or quick.epochs,
        trial_epochs=args.trial_epochs or quick.trial_epochs,
        patience=args.patience or quick.patience,
        inducing_points=args.inducing_points or quick.inducing_points,
        storage=args.storage or default_storage,
        progress=not args.no_progress,
    )
    config = ex.ExperimentConfig(
        runs=args.runs or (1 if args.quick else 10),
        quantities=args.quantities,
        kinds=args.models,
        seed=args.seed,
        study_prefix=args.study_prefix,
        progress=not args.no_progress,
    )
    return config, learner


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f'cannot write {type(value).__name__} as JSON')


def _write_json(path, payload) -> None:
    with open(path, 'w') as handle:
        json.dump(payload, handle, indent=1, default=_json_default, allow_nan=True)
        handle.write('\n')


def _inference_taps_per_s(outcome: ex.Outcome) -> float | None:
    """Taps per second of the three MDN5 models together on the aliasing test set (run 0)."""
    records = [
        r
        for r in outcome.runs
        if r['kind'] == 'mdn' and r['train_set'] == 'aliasing' and r['run'] == 0
    ]
    if len(records) != len(ex.QUANTITY_NAMES):
        return None
    taps = records[0]['tests']['aliasing']['n_test']
    return taps / sum(r['tests']['aliasing']['predict_s'] for r in records)


def _decision_curves(outcome: ex.Outcome) -> dict:
    """Run 0's MDN5 sequential-decision curves on the aliasing test set, per quantity."""
    curves = {}
    for quantity in ('position', 'orientation', 'curvature'):
        predictions = outcome.predictions.get((quantity, 'mdn', 'aliasing', 'aliasing'))
        if predictions is None:
            continue
        labelled = {'mode': difference(predictions.mode, predictions.truth)}
        period = ex.quantities.quantity(quantity).period
        if period is not None:
            labelled = {
                'linear': labelled['mode'],
                'wrap-aware': difference(predictions.mode, predictions.truth, period),
            }
        curves[quantity] = {
            label: rejection_curve(error, predictions.entropy) for label, error in labelled.items()
        }
    return curves


def write_figures(folder, outcome: ex.Outcome, summary: dict) -> list[str]:
    """Every PNG of the experiment; returns their file names."""
    written = []
    for kind in ex.KINDS:
        panels = {(q, *sets): p for (q, k, *sets), p in outcome.predictions.items() if k == kind}
        if not panels:
            continue
        label = ex.KIND_LABELS[kind]
        views = {'entropy': 'mode, coloured by entropy', 'std': 'mean, coloured by std'}
        if kind != 'mdn':
            views = {None: 'prediction'}
        for colour, text in views.items():
            name = f'{label.lower()}_predictions{"_" + colour if colour else ""}.png'
            title = f'{label} test predictions vs truth ({text}, run 0)'
            figures.prediction_grid(os.path.join(folder, name), title, panels, colour)
            written.append(name)
    curves = _decision_curves(outcome)
    shown = {q: c for q, c in curves.items() if q in ('position', 'orientation')}
    if shown:
        targets = {q: target for q, (_, target, _) in ex.RMS_TARGETS.items() if q in shown}
        baselines = {}
        for quantity in shown:
            entry = report.score(
                summary, quantity, 'mdn', ('no_aliasing', 'no_aliasing'), 'rms_mode'
            )
            if entry is not None:
                baselines[quantity] = entry['mean']
        figures.decision_curves(
            os.path.join(folder, 'decision_curves.png'), shown, targets, baselines
        )
        written.append('decision_curves.png')
    panels = {
        q: p
        for (q, k, *sets), p in outcome.predictions.items()
        if k == 'mdn' and sets == ['aliasing', 'aliasing']
    }
    if panels:
        aucs = {}
        for quantity in panels:
            for measure in ('entropy', 'std'):
                entry = report.score(
                    summary, quantity, 'mdn', ('aliasing', 'aliasing'), f'auc_{measure}'
                )
                aucs[(quantity, measure)] = None if entry is None else entry['mean']
        figures.uncertainty_histograms(
            os.path.join(folder, 'uncertainty_histograms.png'), panels, aucs
        )
        written.append('uncertainty_histograms.png')
    return written


def results_readme(command: str, config, learner, wall_s: float, summary, found) -> str:
    """The results folder's README: what was run, then every table."""
    lines = [
        '# Aliasing experiment results',
        '',
        'Command (run from the repository root):',
        '',
        '```',
        command,
        '```',
        '',
        f'Wall time: {wall_s / 60:.1f} min. Runs per model: {config.runs}; BO trials per study: '
        f'{learner.trials}; most epochs per training: {learner.epochs}, per BO trial: '
        f'{learner.trial_epochs}; early-stopping patience: {learner.patience}; GP active set: '
        f'{learner.inducing_points} taps; torch threads: {torch.get_num_threads()}.',
        '',
        '## RMS test error (the paper\'s Table 2): mean ± std over runs',
        '',
        'MDN5 predicts with its mode (mean of the component of largest alpha/sigma), as the '
        'paper; GP and NN with their mean. Paper units.',
        '',
        report.table_markdown(summary),
        '## Uncertainty of the aliasing-trained models on the aliasing test set',
        '',
        report.uncertainty_markdown.__doc__.split('\n\n')[1].strip().replace('\n    ', ' '),
        '',
        report.uncertainty_markdown(summary),
        '## NLL and central-interval coverage',
        '',
        report.coverage_markdown(summary),
        '## Orientation error per stimulus (MDN5, aliasing-trained, aliasing test set; deg)',
        '',
        report.per_stimulus_markdown(summary),
        '## Training and inference times (this machine, under its load at the time)',
        '',
        report.timing_markdown(summary),
        '## Issue 10 goals',
        '',
        report.goals_markdown(found),
    ]
    return '\n'.join(lines)


def _publish(folder: str, out: str, overwrite: bool) -> None:
    """Rename the finished ``folder`` to ``out`` (an old ``out`` goes only with --overwrite)."""
    if os.path.exists(out):
        if not overwrite:
            raise FileExistsError(f'{out} exists (use --overwrite to replace it)')
        old = tempfile.mkdtemp(prefix='.old-', dir=os.path.dirname(out))
        os.replace(out, os.path.join(old, 'results'))
        os.replace(folder, out)
        shutil.rmtree(old)
    else:
        os.replace(folder, out)


def run(args) -> dict:
    """Run the experiment the arguments describe; returns the results JSON payload."""
    started = time.perf_counter()
    out = os.path.abspath(args.out.rstrip('/'))
    if os.path.exists(out) and not args.overwrite:
        raise FileExistsError(f'{args.out} exists (use --overwrite to replace it)')
    parent = os.path.dirname(out)
    os.makedirs(parent, exist_ok=True)
    torch.set_num_threads(args.threads)
    train, test = load_dataset(args.train), load_dataset(args.test)
    for name, data in (('train', train), ('test', test)):
        if not np.all(np.isfinite(data.displacement)):
            raise DatasetError(f'the {name} set {getattr(args, name)} holds NaN or inf inputs')
    folder = tempfile.mkdtemp(prefix=f'.{os.path.basename(out)}.partial-', dir=parent)
    try:
        config, learner_settings = settings_from(args, os.path.join(folder, STUDIES_FILE))
        outcome = ex.run_experiment(config, train, test, Learner(learner_settings))
        summary = ex.summarise(outcome)
        found = report.goals(summary, _inference_taps_per_s(outcome))
        hyper_folder = os.path.join(folder, 'hyperparameters')
        os.makedirs(hyper_folder)
        for (quantity, kind, train_set), entry in outcome.hyperparameters.items():
            _write_json(os.path.join(hyper_folder, f'{quantity}-{kind}-{train_set}.json'), entry)
        pngs = write_figures(folder, outcome, summary)
        with open(os.path.join(folder, 'table.csv'), 'w') as handle:
            handle.write(report.table_csv(summary))
        wall_s = time.perf_counter() - started
        command = 'ros2 run mdn_perception experiment ' + shlex.join(args.argv)
        payload = {
            'command': command,
            'wall_s': wall_s,
            'torch_threads': torch.get_num_threads(),
            'config': {**vars(config), 'learner': vars(learner_settings)},
            'data': {
                'train': {'path': args.train, 'taps': len(train), 'seed': train.attrs.get('seed')},
                'test': {'path': args.test, 'taps': len(test), 'seed': test.attrs.get('seed')},
            },
            'hyperparameters': {
                '-'.join(key): entry for key, entry in outcome.hyperparameters.items()
            },
            'summary': summary,
            'goals': found,
            'inference_taps_per_s_mdn_three_models': _inference_taps_per_s(outcome),
            'decision_curves_run0': {
                quantity: {label: curve.as_dict() for label, curve in labelled.items()}
                for quantity, labelled in _decision_curves(outcome).items()
            },
            'runs': outcome.runs,
            'figures': pngs,
        }
        _write_json(os.path.join(folder, 'results.json'), payload)
        readme = results_readme(command, config, learner_settings, wall_s, summary, found)
        with open(os.path.join(folder, 'README.md'), 'w') as handle:
            handle.write(readme)
        _fsync_files(folder)
        os.chmod(folder, 0o755)  # mkdtemp made it private
        _publish(folder, out, args.overwrite)
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise
    return payload


def _fsync_files(folder: str) -> None:
    for root, _, names in os.walk(folder):
        for name in names:
            with open(os.path.join(root, name), 'rb') as handle:
                os.fsync(handle.fileno())


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = argv
    try:
        payload = run(args)
    except (DatasetError, FileExistsError, ValueError, OptimizeError) as error:
        print(f'experiment: {error}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print('experiment: interrupted; nothing written', file=sys.stderr)
        return 130
    print(report.table_markdown(payload['summary']))
    print(report.goals_markdown(payload['goals']))
    print(f"experiment: wrote {args.out} in {payload['wall_s'] / 60:.1f} min")
    return 0


if __name__ == '__main__':
    sys.exit(main())

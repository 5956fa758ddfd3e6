"""Train one model of one quantity on a tap data set and save it as one file.

    ros2 run mdn_perception train --data train.h5 --quantity position --out position.pt \\
        [--kind mdn|nn] [--subset aliasing|no-aliasing] [--config best.json] [hyperparameters]
    ros2 run mdn_perception train ... --optimize [--kind mdn|nn|gp] [--storage URL] [--trials N]

Hyperparameters come from TrainConfig's defaults, then ``--config`` (a JSON
object of TrainConfig fields, or one holding them under "config", such as the JSON
``optimize`` writes; with "kind": "gp", GPConfig fields), then the flags given on the
command line. With no ``--config``, the L2, learning rate and patience of an MDN or NN that
no flag gives are chosen by a small built-in search on a validation split of the training
taps (``training.search_defaults``; its table is printed and saved in the model file), so
the simulator's L2 of 1.0 is not carried to a real sensor's data; ``--no-search`` keeps
TrainConfig's fixed defaults. With ``--optimize`` the searched ones come from
a Bayesian optimisation instead (``optimize``'s study options; the given ones stay
fixed) and the best is retrained on all the data. Figures are printed in the
paper's units. Exit code 2 for unusable input (missing data, bad configuration).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import fields

import numpy as np
import torch
from tactile_common.dataset import DatasetError

from .data import QUANTITIES, SUBSETS, load_labelled, load_xy
from .mixture import difference
from .model_file import save_model
from .optimize import OptimizeError, train
from .optimize_cli import add_study_arguments, optimise_and_save
from .training import NEURAL_KINDS, ORIENTATION_MODES, TrainConfig, search_defaults, train_model

#: Flags for the TrainConfig fields a user tunes: (flag, field, type, help).
HYPERPARAMETERS = (
    ('--kind', 'kind', str, "model kind: 'mdn' (default), 'nn' or 'gp' (see --config)"),
    ('--hidden-layers', 'hidden_layers', int, 'hidden layers (default 2)'),
    ('--units', 'units', int, 'units per hidden layer (default 256)'),
    ('--dropout', 'dropout', float, 'dropout rate, 0-0.5 in the paper (default 0.1)'),
    ('--l2', 'l2', float, 'L2 coefficient, 0.1-10 in the paper (default 1.0)'),
    ('--components', 'components', int, 'MDN mixture components (default 5)'),
    ('--epochs', 'epochs', int, 'most epochs (default 2000)'),
    ('--patience', 'patience', int, 'early-stopping patience, epochs (default 30)'),
    ('--batch-size', 'batch_size', int, 'batch size (default 256)'),
    ('--lr', 'lr', float, 'initial learning rate (default 1e-3)'),
    ('--val-fraction', 'val_fraction', float, 'validation hold-out (default 0.1)'),
    ('--seed', 'seed', int, 'random seed (default 0)'),
    (
        '--orientation-mode',
        'orientation_mode',
        str,
        "linear (as the paper) or wrap (modulo the data set's period: 180 deg unless declared)",
    ),
)


#: What the built-in search chooses when nothing gives it (training.search_defaults).
SEARCHED = ('l2', 'lr', 'patience')


def add_hyperparameter_arguments(parser: argparse.ArgumentParser) -> None:
    """The TrainConfig flags (default None: 'not given', so --config values survive)."""
    group = parser.add_argument_group('hyperparameters (override --config)')
    for flag, field_name, kind, text in HYPERPARAMETERS:
        choices = None
        if field_name == 'kind':
            choices = ('mdn', 'nn', 'gp')
        elif field_name == 'orientation_mode':
            choices = ORIENTATION_MODES
        group.add_argument(flag, dest=field_name, type=kind, choices=choices, help=text)
    group.add_argument(
        '--no-calibrate',
        dest='calibrate',
        action='store_false',
        default=None,
        help="MDN: keep the network's own sigmas (default: fit one sigma factor on the "
        'validation split)',
    )
    group.add_argument('--config', help='JSON file of TrainConfig fields (e.g. from optimize)')


def given_settings(args: argparse.Namespace) -> dict:
    """The settings --config and the flags give (flags win); ValueError for a bad file."""
    values = {}
    if args.config:
        try:
            with open(args.config) as source:
                loaded = json.load(source)
        except (OSError, json.JSONDecodeError) as error:
            raise ValueError(f'cannot read --config {args.config}: {error}') from None
        if isinstance(loaded, dict) and isinstance(loaded.get('config'), dict):
            loaded = loaded['config']
        if not isinstance(loaded, dict):
            raise ValueError(f'--config {args.config} must hold a JSON object')
        values.update(loaded)
    names = {f.name for f in fields(TrainConfig)}
    for field_name in [h[1] for h in HYPERPARAMETERS] + ['calibrate']:
        value = getattr(args, field_name, None)
        if value is not None and field_name in names:
            values[field_name] = value
    return values


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='ros2 run mdn_perception train',
        description='Train one MDN, NN or GP model of one quantity and save it as one file.',
    )
    parser.add_argument('--data', required=True, help='tap data set (HDF5, tactile_common)')
    parser.add_argument('--quantity', required=True, choices=tuple(QUANTITIES))
    parser.add_argument('--out', required=True, help='model file to write (atomically)')
    parser.add_argument(
        '--subset',
        choices=SUBSETS,
        default='aliasing',
        help="training rows: every tap (default) or the paper's no-aliasing subset",
    )
    parser.add_argument(
        '--threads', type=int, default=1, help='torch CPU threads (default 1; fastest on 2 cores)'
    )
    parser.add_argument('--quiet', action='store_true', help='no progress bar')
    parser.add_argument(
        '--no-search',
        dest='search',
        action='store_false',
        help='train with TrainConfig\'s fixed defaults (L2 1.0, patience 30, lr 1e-3) instead '
        'of choosing the ungiven ones by the built-in search',
    )
    add_hyperparameter_arguments(parser)
    parser.add_argument(
        '--optimize',
        action='store_true',
        help='choose the searched hyperparameters by Bayesian optimisation first (see optimize)',
    )
    add_study_arguments(parser, fixed_settings=False)
    return parser


def searched_settings(settings: dict, args: argparse.Namespace) -> tuple[str, ...]:
    """The settings the built-in search chooses: of L2, learning rate and patience those that
    neither --config nor a flag gives, for a neural kind, unless --no-search."""
    if not getattr(args, 'search', True) or args.config:
        return ()
    if settings.get('kind', 'mdn') not in NEURAL_KINDS:
        return ()
    return tuple(name for name in SEARCHED if name not in settings)


def search_table(search: dict, unit_loss: str) -> list[str]:
    """The built-in search's table as printed lines: every candidate, the chosen one marked."""
    lines = [
        f"built-in search on {search['rows']} training taps (validation: "
        f"{search['validation_fraction']:.0%} of them, <= {search['max_steps']} steps each), "
        f"{search['seconds']:.0f} s:",
        f'  {"L2":>6} {"lr":>7} {"patience":>8} {"epochs":>6} {"best":>5} {unit_loss:>14}',
    ]
    for row in search['tried']:
        mark = '  <- chosen' if row['chosen'] else ''
        lines.append(
            f"  {row['l2']:>6g} {row['lr']:>7g} {row['patience']:>8d} {row['epochs']:>6d} "
            f"{row['best_epoch']:>5d} {row['val_loss']:>14.4f}{mark}"
        )
    chosen = ', '.join(f'{k} {v:g}' for k, v in search['chosen'].items())
    lines.append(f'  chosen: {chosen} (flags or --config fix a setting; --no-search: none)')
    return lines


def train_and_save(settings: dict, args: argparse.Namespace) -> dict:
    """Load the data, train ``settings``' kind, save; returns the printed summary as a dict.

    A GP takes its settings (kernel, lengthscale, ...) from --config, e.g. the JSON an
    optimisation wrote. For a neural kind the settings ``searched_settings`` names are chosen
    first by ``search_defaults`` on the training taps; its table is printed and saved in the
    model file.
    """
    x, y, period = load_labelled(args.data, args.quantity, args.subset)
    kind = settings.get('kind', 'mdn')
    fixed = {k: v for k, v in settings.items() if k != 'kind'}
    started = time.perf_counter()
    if kind in NEURAL_KINDS:
        config = TrainConfig.from_dict({**fixed, 'kind': kind})
        searched = searched_settings(settings, args)
        search = None
        if searched:
            search = search_defaults(
                config, x, y, args.quantity, searched, period, progress=not args.quiet
            )
            loss = 'val NLL (std.)' if kind == 'mdn' else 'val MSE (std.)'
            for line in search_table(search, loss):
                print(line)
            config = TrainConfig.from_dict({**config.to_dict(), **search['chosen']})
        model, history = train_model(
            config, x, y, args.quantity, progress=not args.quiet, label_period=period
        )
        model.hyperparameter_search = search
    else:
        model, history = train(kind, {}, fixed, x, y, args.quantity, progress=not args.quiet)
        model.label_period = period
    save_model(model, args.out)
    mixture = model.predict(x)
    estimate = mixture.mode() if model.kind == 'mdn' else mixture.mean()
    rms = float(np.sqrt(np.mean(difference(estimate, y, mixture.period) ** 2)))
    return {
        'out': args.out,
        'kind': model.kind,
        'quantity': model.quantity,
        'unit': model.unit,
        'rows': int(len(y)),
        'period': period,
        'epochs_run': history.get('epochs_run'),
        'best_epoch': history.get('best_epoch'),
        'best_val_loss': min(history['val_loss']) if history.get('val_loss') else None,
        'inducing_points': history.get('inducing_points'),
        'sigma_scale': history.get('sigma_scale'),
        'train_rms': rms,
        'seconds': time.perf_counter() - started,
    }


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    torch.set_num_threads(max(1, args.threads))
    try:
        # the model's folder first: a missing one would fail only after the whole training
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        if args.optimize:
            base = given_settings(args)
            kind = base.pop('kind', 'mdn')
            x, y = load_xy(args.data, args.quantity, args.subset)
            optimise_and_save(args, kind, base, x, y, progress=not args.quiet)
            return 0
        summary = train_and_save(given_settings(args), args)
    except (DatasetError, OptimizeError, ValueError, OSError) as error:
        print(f'error: {error}', file=sys.stderr)
        return 2
    unit = summary['unit']
    if summary['kind'] == 'gp':
        size = f"{summary['inducing_points']} inducing points"
    else:
        size = f"{summary['epochs_run']} epochs (best {summary['best_epoch']})"
        if summary['sigma_scale'] is not None:
            size += f", sigmas x {summary['sigma_scale']:.3f} (calibrated)"
    if summary['period'] is not None:
        size += f", period {summary['period']:g} {unit}"
    print(
        f"{summary['kind']} {summary['quantity']}: {summary['rows']} taps, {size}, "
        f"{summary['seconds']:.1f} s, training RMS {summary['train_rms']:.3f} {unit} "
        f"-> {summary['out']}"
    )
    return 0


if __name__ == '__main__':
    sys.exit(main())

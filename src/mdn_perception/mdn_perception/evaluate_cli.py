"""``ros2 run mdn_perception evaluate``: score trained models on any tap data set.

    ros2 run mdn_perception evaluate --model models/position.pt [--model ...] --data test.h5 \\
        [--out DIR] [--json] [--subset aliasing|no-aliasing] [--bins 10]

Works on simulated and real data alike: only the displacements and the label column of each
model's quantity are needed (no stimulus column; a stimulus of 0 means unknown). Per quantity,
in the paper's units (mm, deg, LROC): RMS and MAE of the mode and of the mean (a periodic label
also wrap-aware, modulo the period the model file declares: orientation 180 deg for a ridge, 360
for an edge, 180 for a file without one; a data set that declares another period for the
label is refused), the mean negative log-likelihood, the 50 % and 90 % central
interval coverage; the error after rejecting 10 %, 20 %, ... 90 % of the taps by entropy and by
std; and the errors binned along each label. ``--out DIR`` writes ``evaluation.md`` (tables),
``evaluation.json`` and one PNG per quantity; ``--json`` prints one JSON object on stdout, keyed
by quantity (``{"position": {"mae_mode": ..., "coverage_90": ..., "mae_mode_reject_10pct": ...},
...}``), and everything else on stderr.

Taps whose displacements are not finite, or whose label is missing (nan), are left out and
counted. Exit code 2 for unusable input (missing or corrupt model or data file, models and data
of different marker counts, two models of one quantity).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from tactile_common.atomic_file import write_atomically
from tactile_common.dataset import DatasetError, load_dataset
from tqdm import tqdm

from . import evaluation as ev
from .data import QUANTITIES, SUBSETS, dataset_period, no_aliasing_mask
from .mixture import Mixture, difference
from .model_file import ModelFileError, load_model

#: Fractions of taps rejected (highest uncertainty first) in the rejection curves.
REJECT_FRACTIONS = tuple(round(0.1 * k, 1) for k in range(1, 10))
#: The uncertainties a tap can be rejected by.
UNCERTAINTIES = ('entropy', 'std')
#: Label columns the errors are binned along; the stimulus is binned per value.
BINNED_LABELS = ('position_mm', 'orientation_deg', 'lroc', 'stimulus')
#: Rows per forward pass.
BATCH = 4096


class EvaluationError(Exception):
    """The models or the data cannot be evaluated together."""


def predict(model, x: np.ndarray, progress: bool = True) -> Mixture:
    """The model's mixture for every row of ``x``, in batches, with a progress bar."""
    batches = range(0, len(x), BATCH)
    parts = [
        model.predict(x[start : start + BATCH])
        for start in tqdm(batches, desc=f'{model.quantity}', unit='batch', disable=not progress)
    ]
    return Mixture.concatenate(parts)


def _pct(fraction: float) -> str:
    return f'{int(round(fraction * 100))}pct'


def score_quantity(
    mixture: Mixture, truth: np.ndarray, labels: dict, wrap_period=None, bins: int = 10
) -> dict:
    """Every score of one quantity's predictions against ``truth`` (paper units).

    ``labels``: label columns (same rows) to bin the mode's error along; ``wrap_period`` (the
    label's period, paper units) adds wrap-aware errors (``*_wrap``).
    """
    points = {'mode': mixture.mode(), 'mean': mixture.mean()}
    errors = {name: difference(point, truth, mixture.period) for name, point in points.items()}
    scores = {'taps': int(truth.size)}
    for name, error in errors.items():
        scores[f'mae_{name}'] = ev.mae(error)
        scores[f'rms_{name}'] = ev.rms(error)
        if wrap_period is not None:
            wrapped = difference(points[name], truth, wrap_period)
            scores[f'mae_{name}_wrap'] = ev.mae(wrapped)
            scores[f'rms_{name}_wrap'] = ev.rms(wrapped)
    fitted = ev.score_mixture(mixture, truth)
    scores.update({k: v for k, v in fitted.items() if k not in scores})
    uncertainties = {'entropy': mixture.entropy(), 'std': mixture.std()}
    scores['rejection'] = {}
    for by, uncertainty in uncertainties.items():
        suffix = '' if by == 'entropy' else '_by_std'
        curve = {'rejected': list(REJECT_FRACTIONS), 'mae_mode': [], 'rms_mode': []}
        for fraction in REJECT_FRACTIONS:
            kept = ev.kept_after_rejecting(errors['mode'], uncertainty, fraction)
            curve['mae_mode'].append(ev.mae(kept))
            curve['rms_mode'].append(ev.rms(kept))
            scores[f'mae_mode_reject_{_pct(fraction)}{suffix}'] = curve['mae_mode'][-1]
            scores[f'rms_mode_reject_{_pct(fraction)}{suffix}'] = curve['rms_mode'][-1]
        scores['rejection'][by] = curve
    scores['binned'] = {
        name: ev.binned_errors(
            errors['mode'], values, bins=bins, categorical=name == 'stimulus'
        ).as_dict()
        for name, values in labels.items()
        if values.size == truth.size and np.all(np.isfinite(values)) and np.ptp(values) > 0
    }
    return scores


def evaluate(model_paths, data_path, subset: str = 'aliasing', bins: int = 10, progress=True):
    """{quantity: scores} for each model file on the data set; EvaluationError if unusable."""
    try:
        data = load_dataset(data_path)
    except DatasetError as error:
        raise EvaluationError(str(error)) from None
    x_all = np.asarray(data.displacement, dtype=np.float32)
    finite_rows = np.all(np.isfinite(x_all), axis=1)
    results = {}
    for path in model_paths:
        try:
            model = load_model(path, input_length=x_all.shape[1])
        except ModelFileError as error:
            raise EvaluationError(str(error)) from None
        if model.quantity in results:
            raise EvaluationError(
                f'two models of {model.quantity} given ({path}); evaluate one per quantity'
            )
        spec = QUANTITIES[model.quantity]
        wrap_period = model.label_period
        if spec.column in data.periods and dataset_period(data, model.quantity) != wrap_period:
            raise EvaluationError(
                f'{data_path} declares {spec.column} period {data.periods[spec.column]}, '
                f'but {path} was trained with period {wrap_period}: its errors would be '
                'measured modulo the wrong period (train a model on data of this period)'
            )
        truth_all = np.asarray(getattr(data, spec.column), dtype=np.float64)
        keep = finite_rows & np.isfinite(truth_all)
        if subset == 'no-aliasing':
            keep &= no_aliasing_mask(data, model.quantity)
        if not keep.any():
            raise EvaluationError(
                f'{data_path} has no tap with finite displacements and a {spec.column} label'
            )
        labels = {
            name: np.asarray(getattr(data, name), dtype=np.float64)[keep] for name in BINNED_LABELS
        }
        if np.any(labels['stimulus'] <= 0):  # 0: unknown, as on a rig's data
            del labels['stimulus']
        mixture = predict(model, x_all[keep], progress)
        scores = score_quantity(mixture, truth_all[keep], labels, wrap_period, bins)
        scores.update(
            unit=spec.unit,
            period=wrap_period,
            model=str(path),
            model_id=model.model_id,
            skipped_non_finite_displacement=int((~finite_rows).sum()),
            skipped_missing_label=int((finite_rows & ~np.isfinite(truth_all)).sum()),
        )
        results[model.quantity] = scores
    return results


def _fmt(value, spec: str = '.3f') -> str:
    return 'n/a' if value is None or not np.isfinite(value) else format(value, spec)


def markdown(results: dict, data_path) -> str:
    """The scores as Markdown tables (paper units)."""
    lines = [
        f'# Evaluation on `{data_path}`',
        '',
        'Errors of the mode and the mean in the paper\'s units; a periodic label also '
        'wrap-aware (modulo the period its model file declares). NLL: mean negative '
        'log-likelihood per tap. Coverage: share of truths inside the central 50 % / 90 % '
        'interval.',
        '',
        '| quantity | unit | taps | MAE mode | RMS mode | MAE mean | RMS mean | NLL '
        '| cov. 50 % | cov. 90 % |',
        '|---|---|---|---|---|---|---|---|---|---|',
    ]
    for quantity, s in results.items():
        lines.append(
            f'| {quantity} | {s["unit"]} | {s["taps"]} | {_fmt(s["mae_mode"])} '
            f'| {_fmt(s["rms_mode"])} | {_fmt(s["mae_mean"])} | {_fmt(s["rms_mean"])} '
            f'| {_fmt(s["nll"])} | {_fmt(s["coverage_50"], ".1%")} '
            f'| {_fmt(s["coverage_90"], ".1%")} |'
        )
        if 'mae_mode_wrap' in s:
            lines.append(
                f'| {quantity} (modulo {s["period"]:g}) | {s["unit"]} | {s["taps"]} '
                f'| {_fmt(s["mae_mode_wrap"])} '
                f'| {_fmt(s["rms_mode_wrap"])} | {_fmt(s["mae_mean_wrap"])} '
                f'| {_fmt(s["rms_mean_wrap"])} | | | |'
            )
    lines += ['', '## Error of the mode after rejecting the most uncertain taps', '']
    header = ' | '.join(f'{int(f * 100)} %' for f in REJECT_FRACTIONS)
    lines += [
        f'| quantity | by | measure | {header} |',
        '|---|---|---|' + '---|' * len(REJECT_FRACTIONS),
    ]
    for quantity, s in results.items():
        for by, curve in s['rejection'].items():
            for measure in ('mae_mode', 'rms_mode'):
                cells = ' | '.join(_fmt(v) for v in curve[measure])
                lines.append(f'| {quantity} ({s["unit"]}) | {by} | {measure} | {cells} |')
    lines += ['', '## MAE of the mode along each label', '']
    for quantity, s in results.items():
        for label, binned in s['binned'].items():
            lines.append(f'{quantity} ({s["unit"]}) along `{label}`:')
            lines.append('')
            if 'values' in binned:
                bins = [f'{v:g}' for v in binned['values']]
            else:
                e = binned['edges']
                bins = [f'{e[i]:.3g}..{e[i + 1]:.3g}' for i in range(len(e) - 1)]
            lines.append('| bin | ' + ' | '.join(bins) + ' |')
            lines.append('|---|' + '---|' * len(bins))
            lines.append('| taps | ' + ' | '.join(str(c) for c in binned['count']) + ' |')
            lines.append('| MAE | ' + ' | '.join(_fmt(v) for v in binned['mae']) + ' |')
            lines.append('')
    skipped = {q: s['skipped_non_finite_displacement'] for q, s in results.items()}
    lines.append(
        f'Taps left out for non-finite displacements: {max(skipped.values(), default=0)}.'
    )
    return '\n'.join(lines) + '\n'


def figure(path, quantity: str, scores: dict) -> None:
    """One PNG: the rejection curves, and the mode's MAE along each label."""
    import io

    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    binned = scores['binned']
    panels = 1 + len(binned)
    columns = min(panels, 3)
    rows = -(-panels // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(4.4 * columns, 3.6 * rows), squeeze=False)
    axes = axes.ravel()
    axis = axes[0]
    for by, curve in scores['rejection'].items():
        fractions = [0.0, *curve['rejected']]
        axis.plot(fractions, [scores['mae_mode'], *curve['mae_mode']], marker='o', label=by)
    axis.set_xlabel('fraction of taps rejected')
    axis.set_ylabel(f'MAE of the mode ({scores["unit"]})')
    axis.set_title(f'{quantity}: rejecting by uncertainty')
    axis.legend(title='rejected by')
    for axis, (label, b) in zip(axes[1:panels], binned.items(), strict=True):
        if 'values' in b:
            centres, width = np.asarray(b['values']), 0.8
        else:
            edges = np.asarray(b['edges'])
            centres, width = (edges[1:] + edges[:-1]) / 2, 0.9 * np.diff(edges)
        axis.bar(centres, np.nan_to_num(b['mae']), width=width)
        axis.set_xlabel(label)
        axis.set_ylabel(f'MAE of the mode ({scores["unit"]})')
        axis.set_title(f'{quantity} error along {label}')
    for axis in axes[panels:]:
        axis.set_visible(False)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format='png', dpi=110)
    plt.close(fig)
    write_atomically(path, buffer.getvalue())


def summary_lines(results: dict) -> list[str]:
    """The headline figures, one line per quantity (paper units)."""
    lines = []
    for quantity, s in results.items():
        wrap = ''
        if 'mae_mode_wrap' in s:
            wrap = f', MAE mode modulo {s["period"]:g} {s["unit"]} {_fmt(s["mae_mode_wrap"])}'
        lines.append(
            f'{quantity} ({s["unit"]}, {s["taps"]} taps): MAE mode {_fmt(s["mae_mode"])}, '
            f'RMS mode {_fmt(s["rms_mode"])}, MAE mean {_fmt(s["mae_mean"])}{wrap}; '
            f'NLL {_fmt(s["nll"])}; coverage 50/90 % {_fmt(s["coverage_50"], ".1%")} / '
            f'{_fmt(s["coverage_90"], ".1%")}; MAE mode after rejecting 10 % by entropy '
            f'{_fmt(s["mae_mode_reject_10pct"])}, by std {_fmt(s["mae_mode_reject_10pct_by_std"])}'
        )
    return lines


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog='evaluate', description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument('--model', action='append', required=True, help='a model file (repeat)')
    parser.add_argument('--data', required=True, help='the tap data set to score on (HDF5)')
    parser.add_argument('--out', help='folder for evaluation.md, evaluation.json and PNGs')
    parser.add_argument('--json', action='store_true', help='one JSON object on stdout')
    parser.add_argument('--subset', choices=SUBSETS, default='aliasing')
    parser.add_argument('--bins', type=int, default=10, help='bins per label (default 10)')
    args = parser.parse_args(argv)
    if args.bins < 1:
        parser.error('--bins must be at least 1')
    try:
        results = evaluate(args.model, args.data, args.subset, args.bins)
    except EvaluationError as error:
        print(f'evaluate: {error}', file=sys.stderr)
        return 2
    text_out = sys.stderr if args.json else sys.stdout
    for line in summary_lines(results):
        print(line, file=text_out)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        write_atomically(out / 'evaluation.md', markdown(results, args.data))
        write_atomically(out / 'evaluation.json', json.dumps(results, indent=1) + '\n')
        for quantity, scores in results.items():
            figure(out / f'{quantity}.png', quantity, scores)
        print(f'wrote {out}/evaluation.md, evaluation.json and PNGs', file=text_out)
    if args.json:
        print(json.dumps(results))
    return 0


if __name__ == '__main__':
    sys.exit(main())

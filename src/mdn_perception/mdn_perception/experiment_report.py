"""The experiment's tables and goals from its summary (experiment.summarise): the paper's
Table 2 equivalent (mean and std over runs of the RMS test error, paper units) as Markdown
and CSV, the uncertainty scores, and each goal of issue 10 with its number, met or not.

ROS-free.
"""

from __future__ import annotations

import csv
import io

from .experiment import EVALUATIONS, KIND_LABELS, RMS_TARGETS
from .experiment_figures import UNITS

EVALUATION_TITLES = {
    ('no_aliasing', 'no_aliasing'): 'no-aliasing',
    ('aliasing', 'aliasing'): 'aliasing',
    ('aliasing', 'no_aliasing'): 'aliasing-trained, no-aliasing test',
}
#: Table rows: (quantity, score, label). MDN5's point prediction is its mode, as the paper.
TABLE_ROWS = (
    ('position', 'rms_mode', 'position (mm)'),
    ('orientation', 'rms_mode', 'orientation (deg, linear as the paper)'),
    ('orientation', 'rms_mode_wrap', 'orientation (deg, wrap-aware mod 180)'),
    ('curvature', 'rms_mode', 'curvature (LROC)'),
)

#: The untuned probe's figures that the tuned models must beat (issue 10's goals table).
PROBE = {
    ('mdn', 'position'): 1.62,
    ('nn', 'position'): 1.81,
    ('mdn', 'orientation'): 14.8,
    ('nn', 'orientation'): 20.7,
    ('mdn', 'curvature'): 0.081,
    ('nn', 'curvature'): 0.089,
}
PROBE_AFTER_REJECTING = {('position', '0.4'): 0.79, ('position', '0.5'): 0.70}
PROBE_AFTER_REJECTING.update({('orientation', '0.4'): 3.9})
PROBE_AUC = {
    ('position', 'entropy'): 0.854,
    ('orientation', 'entropy'): 0.788,
    ('curvature', 'entropy'): 0.876,
    ('position', 'std'): 0.813,
    ('orientation', 'std'): 0.762,
    ('curvature', 'std'): 0.503,
}
COVERAGE_RANGE = (0.85, 0.95)
INFERENCE_GOAL_TAPS_PER_S = 10_000


def _key(sets) -> str:
    return f'{sets[0]}->{sets[1]}'


def score(summary: dict, quantity: str, kind: str, sets, name: str) -> dict | None:
    """{'mean', 'std', 'n', ...} of one score, or None where it was not run."""
    return summary.get(quantity, {}).get(kind, {}).get(_key(sets), {}).get(name)


def _cell(entry: dict | None, digits: int) -> str:
    if entry is None or entry.get('mean') is None:
        return 'n/a'
    return f"{entry['mean']:.{digits}f} ± {entry['std']:.{digits}f}"


def _digits(quantity: str) -> int:
    return 3 if quantity == 'curvature' else 2


def table_rows(summary: dict) -> list[dict]:
    """One row per (quantity, error, model, evaluation) with mean and std of the RMS."""
    rows = []
    for quantity, name, label in TABLE_ROWS:
        for kind, kind_label in KIND_LABELS.items():
            for sets in EVALUATIONS:
                entry = score(summary, quantity, kind, sets, name)
                if entry is None:
                    continue
                rows.append(
                    {
                        'quantity': quantity,
                        'error': label,
                        'unit': UNITS[quantity],
                        'model': kind_label,
                        'train_set': sets[0],
                        'test_set': sets[1],
                        'rms_mean': entry['mean'],
                        'rms_std': entry['std'],
                        'runs': entry['n'],
                    }
                )
    return rows


def table_csv(summary: dict) -> str:
    rows = table_rows(summary)
    out = io.StringIO()
    fields = list(rows[0]) if rows else ['quantity']
    writer = csv.DictWriter(out, fieldnames=fields, lineterminator='\n')
    writer.writeheader()
    writer.writerows(rows)
    return out.getvalue()


def table_markdown(summary: dict) -> str:
    """The Table 2 equivalent: RMS test error, mean ± std over runs (paper units)."""
    header = ['quantity', 'model'] + [EVALUATION_TITLES[sets] for sets in EVALUATIONS]
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    for quantity, name, label in TABLE_ROWS:
        for kind, kind_label in KIND_LABELS.items():
            cells = [
                _cell(score(summary, quantity, kind, sets, name), _digits(quantity))
                for sets in EVALUATIONS
            ]
            if all(cell == 'n/a' for cell in cells):
                continue
            lines.append('| ' + ' | '.join([label, kind_label] + cells) + ' |')
    return '\n'.join(lines) + '\n'


def _goal(name: str, value, met: bool | None, wanted: str, detail: str = '') -> dict:
    return {'goal': name, 'value': value, 'wanted': wanted, 'met': met, 'detail': detail}


def _mean(entry):
    return None if entry is None else entry.get('mean')


def _below(value, limit) -> bool | None:
    return None if value is None else bool(value < limit)


def goals(summary: dict, inference_taps_per_s: float | None) -> list[dict]:
    """Issue 10's goals, each with the measured number (a mean over runs) and whether met."""
    found = []
    transfer = ('aliasing', 'no_aliasing')
    aliasing = ('aliasing', 'aliasing')
    for (kind, quantity), probe in PROBE.items():
        value = _mean(score(summary, quantity, kind, transfer, 'rms_mode'))
        found.append(
            _goal(
                f'{KIND_LABELS[kind]} trained on aliasing, no-aliasing test: {quantity} RMS '
                f'({UNITS[quantity]}{", linear" if quantity == "orientation" else ""})',
                value,
                _below(value, probe),
                f'< probe {probe}',
            )
        )
    for (quantity, fraction), probe in PROBE_AFTER_REJECTING.items():
        name = f'rms_mode_after_rejecting.{fraction}'
        value = _mean(score(summary, quantity, 'mdn', aliasing, name))
        found.append(
            _goal(
                f'MDN5 aliasing test: {quantity} RMS after rejecting the '
                f'{float(fraction):.0%} highest-entropy taps ({UNITS[quantity]})',
                value,
                _below(value, probe),
                f'< probe {probe}',
            )
        )
    for (quantity, measure), probe in PROBE_AUC.items():
        value = _mean(score(summary, quantity, 'mdn', aliasing, f'auc_{measure}'))
        found.append(
            _goal(
                f'MDN5 {quantity} model: ROC AUC of {measure} for aliasing-subset taps',
                value,
                None if value is None else bool(value > probe),
                f'> probe {probe}',
            )
        )
    for quantity, (error, target, most) in RMS_TARGETS.items():
        rejection = _mean(score(summary, quantity, 'mdn', aliasing, 'target.rejection'))
        reached = score(summary, quantity, 'mdn', aliasing, 'target.reached')
        runs_reached = None if reached is None else reached['fraction_true']
        found.append(
            _goal(
                f'MDN5 aliasing test: rejection (entropy threshold) that brings {quantity} '
                f'RMS ({"wrap-aware" if error.endswith("wrap") else "mode"}) to {target} '
                f'{UNITS[quantity]}',
                rejection,
                None if rejection is None else bool(runs_reached == 1.0 and rejection <= most),
                f'<= {most:.0%} rejected',
                f'target reached in {runs_reached:.0%} of runs'
                if runs_reached is not None
                else '',
            )
        )
    for sets in EVALUATIONS:
        for quantity in ('position', 'orientation', 'curvature'):
            value = _mean(score(summary, quantity, 'mdn', sets, 'coverage_90'))
            low, high = COVERAGE_RANGE
            found.append(
                _goal(
                    f'MDN5 {quantity}, {EVALUATION_TITLES[sets]}: 90 % interval coverage',
                    value,
                    None if value is None else bool(low <= value <= high),
                    f'{low:.0%} to {high:.0%}',
                )
            )
    found.append(
        _goal(
            'batch inference, the three MDN5 models together (taps/s, experiment timing)',
            inference_taps_per_s,
            None
            if inference_taps_per_s is None
            else bool(inference_taps_per_s >= INFERENCE_GOAL_TAPS_PER_S),
            f'>= {INFERENCE_GOAL_TAPS_PER_S}',
        )
    )
    return found


def goals_markdown(found: list[dict]) -> str:
    lines = ['| goal | measured | wanted | met |', '|---|---|---|---|']
    for goal in found:
        value = goal['value']
        text = 'n/a' if value is None else f'{value:.4g}'
        if goal['detail']:
            text += f" ({goal['detail']})"
        met = {True: 'yes', False: '**no**', None: 'n/a'}[goal['met']]
        lines.append(f"| {goal['goal']} | {text} | {goal['wanted']} | {met} |")
    return '\n'.join(lines) + '\n'


UNCERTAINTY_COLUMNS = (
    ('ROC AUC entropy', 'auc_entropy', 3),
    ('ROC AUC std', 'auc_std', 3),
    ('NLL (nats)', 'nll', 3),
    ('50 % coverage', 'coverage_50', 3),
    ('90 % coverage', 'coverage_90', 3),
    ('RMS, 40 % rejected', 'rms_mode_after_rejecting.0.4', 3),
    ('RMS, 50 % rejected', 'rms_mode_after_rejecting.0.5', 3),
    ('rejection for the RMS goal', 'target.rejection', 3),
)


def uncertainty_markdown(summary: dict) -> str:
    """Uncertainty scores of the aliasing-trained models on the aliasing test set.

    AUC: how well entropy or std flags the taps outside the quantity's no-aliasing subset.
    RMS after rejecting: the mode's error of the taps left after rejecting the
    highest-entropy ones (linear errors; the goal's rejection for orientation is wrap-aware).
    """
    header = ['quantity', 'model'] + [label for label, _, _ in UNCERTAINTY_COLUMNS]
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    sets = ('aliasing', 'aliasing')
    for quantity in UNITS:
        for kind, kind_label in KIND_LABELS.items():
            cells = [
                _cell(score(summary, quantity, kind, sets, name), digits)
                for _, name, digits in UNCERTAINTY_COLUMNS
            ]
            if all(cell == 'n/a' for cell in cells):
                continue
            lines.append('| ' + ' | '.join([quantity, kind_label] + cells) + ' |')
    return '\n'.join(lines) + '\n'


def coverage_markdown(summary: dict) -> str:
    """Interval coverage and NLL of every model on every evaluation, and the MDN's sigma
    factor (calibration.py: fitted on the validation split of its training set)."""
    header = ['quantity', 'model', 'evaluation', 'NLL (nats)', '50 % coverage', '90 % coverage']
    header.append('sigma factor')
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    for quantity in UNITS:
        for kind, kind_label in KIND_LABELS.items():
            for sets in EVALUATIONS:
                names = ('nll', 'coverage_50', 'coverage_90')
                cells = [_cell(score(summary, quantity, kind, sets, n), 3) for n in names]
                if all(cell == 'n/a' for cell in cells):
                    continue
                entry = summary.get(quantity, {}).get(kind, {})
                cells.append(_cell(entry.get(f'sigma_scale_{sets[0]}'), 3))
                lines.append(
                    '| '
                    + ' | '.join([quantity, kind_label, EVALUATION_TITLES[sets]] + cells)
                    + ' |'
                )
    return '\n'.join(lines) + '\n'


def per_stimulus_markdown(summary: dict) -> str:
    """MDN5 (aliasing-trained) orientation RMS per stimulus on the aliasing test set."""
    sets = ('aliasing', 'aliasing')
    columns = (
        ('all taps, linear', 'rms_mode_per_stimulus'),
        ('all taps, wrap-aware', 'rms_mode_wrap_per_stimulus'),
        (
            '40 % highest entropy rejected, wrap-aware',
            'rms_mode_wrap_per_stimulus_after_rejecting_0.4',
        ),
    )
    header = ['stimulus'] + [label for label, _ in columns]
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    for stimulus in range(1, 10):
        cells = [
            _cell(score(summary, 'orientation', 'mdn', sets, f'{name}.{stimulus}'), 2)
            for _, name in columns
        ]
        if all(cell == 'n/a' for cell in cells):
            continue
        lines.append('| ' + ' | '.join([str(stimulus)] + cells) + ' |')
    return '\n'.join(lines) + '\n'


def timing_markdown(summary: dict) -> str:
    """Training time per run and prediction time per test set, mean ± std over runs (s)."""
    header = ['quantity', 'model', 'train, no-aliasing (s)', 'train, aliasing (s)']
    header += ['predict, aliasing test (s)', 'taps']
    lines = ['| ' + ' | '.join(header) + ' |', '|' + '---|' * len(header)]
    for quantity in UNITS:
        for kind, kind_label in KIND_LABELS.items():
            entry = summary.get(quantity, {}).get(kind)
            if entry is None:
                continue
            predict = score(summary, quantity, kind, ('aliasing', 'aliasing'), 'predict_s')
            taps = score(summary, quantity, kind, ('aliasing', 'aliasing'), 'n_test')
            cells = [
                _cell(entry.get('train_s_no_aliasing'), 1),
                _cell(entry.get('train_s_aliasing'), 1),
                _cell(predict, 3),
                'n/a' if taps is None else f"{taps['mean']:.0f}",
            ]
            lines.append('| ' + ' | '.join([quantity, kind_label] + cells) + ' |')
    return '\n'.join(lines) + '\n'

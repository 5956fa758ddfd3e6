"""The experiment's figures as PNGs (matplotlib, Agg): predictions against truth, the
sequential-decision curves, and entropy and std histograms for aliased and clean taps.

ROS-free. Each function takes the ``Predictions`` of experiment.py (arrays in the paper's
units) and writes one PNG.
"""

from __future__ import annotations

import matplotlib

matplotlib.use('Agg')

import matplotlib.pyplot as plt  # noqa: E402  (after choosing the backend)
import numpy as np  # noqa: E402

from .evaluation import rms  # noqa: E402
from .mixture import difference  # noqa: E402

SET_TITLES = {
    ('no_aliasing', 'no_aliasing'): 'no-aliasing',
    ('aliasing', 'aliasing'): 'aliasing',
    ('aliasing', 'no_aliasing'): 'aliasing-trained, no-aliasing test',
}
UNITS = {'position': 'mm', 'orientation': 'deg', 'curvature': 'LROC'}
AXIS_LABELS = {quantity: f'{quantity} ({unit})' for quantity, unit in UNITS.items()}
DPI = 110


def _save(figure, path) -> None:
    figure.savefig(path, dpi=DPI)
    plt.close(figure)


def _truth_line(axis, truth) -> None:
    low, high = float(np.min(truth)), float(np.max(truth))
    axis.plot([low, high], [low, high], color='red', linewidth=1.0)


def prediction_grid(path, title: str, panels: dict, colour: str | None = None) -> None:
    """Prediction against truth, one row per quantity and one column per (train, test) set.

    ``panels`` maps (quantity, train_set, test_set) to Predictions. ``colour`` None plots the
    mode in one colour (GP, NN); 'entropy' plots the mode coloured by entropy, 'std' the mean
    coloured by std (the paper's two MDN views).
    """
    quantities = list(dict.fromkeys(q for q, _, _ in panels))
    columns = [key for key in SET_TITLES if any((q, *key) in panels for q in quantities)]
    figure, axes = plt.subplots(
        len(quantities),
        len(columns),
        figsize=(4.2 * len(columns), 3.6 * len(quantities)),
        squeeze=False,
        constrained_layout=True,
    )
    for row, quantity in enumerate(quantities):
        for column, sets in enumerate(columns):
            axis = axes[row][column]
            predictions = panels.get((quantity, *sets))
            if predictions is None:
                axis.set_axis_off()
                continue
            point = predictions.mean if colour == 'std' else predictions.mode
            error = difference(point, predictions.truth)
            if colour is None:
                axis.scatter(predictions.truth, point, s=2, alpha=0.4, color='tab:blue')
            else:
                values = getattr(predictions, colour)
                order = np.argsort(values)
                dots = axis.scatter(
                    predictions.truth[order], point[order], c=values[order], s=2, cmap='viridis'
                )
                figure.colorbar(dots, ax=axis, label=colour)
            _truth_line(axis, predictions.truth)
            axis.set_title(f'{SET_TITLES[sets]}\nRMS {rms(error):.3g}', fontsize=9)
            axis.set_xlabel(f'true {AXIS_LABELS[quantity]}')
            axis.set_ylabel(f'predicted {AXIS_LABELS[quantity]}')
    figure.suptitle(title)
    _save(figure, path)


def decision_curves(path, curves: dict, targets: dict, baselines: dict) -> None:
    """RMS error of the accepted taps and rejection rate against the entropy threshold.

    ``curves`` maps a quantity to {label: RejectionCurve} (e.g. 'linear', 'wrap-aware'), all
    over the same thresholds; ``targets`` and ``baselines`` map a quantity to a horizontal line
    each (the goal, and the no-aliasing MDN5 RMS).
    """
    figure, axes = plt.subplots(
        1, len(curves), figsize=(5.4 * len(curves), 4.0), squeeze=False, constrained_layout=True
    )
    for axis, (quantity, labelled) in zip(axes[0], curves.items(), strict=True):
        unit = UNITS[quantity]
        for label, curve in labelled.items():
            axis.plot(curve.thresholds, curve.rms, label=f'RMS error ({label})')
        if quantity in targets:
            axis.axhline(targets[quantity], color='green', linestyle=':', label='goal')
        if quantity in baselines:
            axis.axhline(
                baselines[quantity], color='grey', linestyle='--', label='no-aliasing MDN5'
            )
        axis.set_xlabel('entropy threshold (nats)')
        axis.set_ylabel(f'RMS error of accepted taps ({unit})')
        axis.set_ylim(bottom=0)
        twin = axis.twinx()
        first = next(iter(labelled.values()))
        twin.plot(first.thresholds, 100 * first.rejection, color='black', label='rejected')
        twin.set_ylabel('taps rejected (%)')
        twin.set_ylim(0, 100)
        lines = axis.get_legend_handles_labels()
        twin_lines = twin.get_legend_handles_labels()
        axis.legend(lines[0] + twin_lines[0], lines[1] + twin_lines[1], fontsize=8)
        axis.set_title(f'{quantity}: MDN5 trained and tested on aliasing data', fontsize=10)
    _save(figure, path)


def uncertainty_histograms(path, panels: dict, aucs: dict) -> None:
    """Entropy and std of aliased and clean test taps, one row per quantity.

    ``panels`` maps a quantity to the Predictions of the aliasing-trained MDN5 on the aliasing
    test set; ``aucs`` maps (quantity, 'entropy' | 'std') to the ROC AUC shown in the title.
    """
    figure, axes = plt.subplots(
        len(panels), 2, figsize=(9.0, 3.0 * len(panels)), squeeze=False, constrained_layout=True
    )
    for row, (quantity, predictions) in enumerate(panels.items()):
        for column, measure in enumerate(('entropy', 'std')):
            axis = axes[row][column]
            values = getattr(predictions, measure)
            bins = np.linspace(np.min(values), np.max(values), 50)
            for selected, label, colour in (
                (~predictions.aliased, 'clean (no-aliasing subset)', 'tab:blue'),
                (predictions.aliased, 'aliased (outside it)', 'tab:red'),
            ):
                axis.hist(
                    values[selected], bins, alpha=0.55, color=colour, label=label, density=True
                )
            unit = 'nats' if measure == 'entropy' else UNITS[quantity]
            axis.set_xlabel(f'{measure} ({unit})')
            axis.set_ylabel('density')
            auc = aucs.get((quantity, measure))
            auc_text = '' if auc is None else f', ROC AUC {auc:.3f}'
            axis.set_title(f'{quantity} model: {measure}{auc_text}', fontsize=10)
            axis.legend(fontsize=8)
    _save(figure, path)

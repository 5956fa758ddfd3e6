"""The perceived quantities, their units, and the paper's data subsets.

ROS-free. Data sets are the tactile_common HDF5 files (``generate_dataset`` or a
rig recording); ``load_xy`` returns the 254-element displacement inputs in pixels
and one label column in the paper's units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from tactile_common.dataset import Dataset, load_dataset, require_finite


@dataclass(frozen=True)
class Quantity:
    """One perceived quantity: its label column, the paper's unit and the messages' SI unit."""

    name: str
    column: str
    unit: str  # the paper's unit: CLI output, tables, plots, model files
    si_unit: str  # the unit string QuantityEstimate carries
    si_scale: float  # SI value = si_scale * value in the paper's unit
    #: The label's period in the paper's unit where no data set or model file declares one
    #: (``default_period``); None: linear.
    period: float | None


QUANTITIES = {
    'position': Quantity('position', 'position_mm', 'mm', 'm', 1e-3, None),
    'orientation': Quantity('orientation', 'orientation_deg', 'deg', 'rad', math.pi / 180, 180.0),
    'curvature': Quantity('curvature', 'lroc', 'LROC', 'lroc', 1.0, None),
}

#: The flat stimulus: every position on it feels the same.
FLAT_STIMULUS = 9
#: The sharpest stimuli, which the skin cannot conform to (dropped for curvature).
SHARP_STIMULI = (1, 2, 3)
#: |position| limits (mm) of the no-aliasing subsets: position/orientation, curvature.
POSITION_LIMIT_MM = 10.0
CURVATURE_POSITION_LIMIT_MM = 5.0
#: The training/test sets the paper uses: every tap, or the no-aliasing subset.
SUBSETS = ('aliasing', 'no-aliasing')


def quantity(name: str) -> Quantity:
    """The Quantity called ``name``; a ValueError naming the choices otherwise."""
    try:
        return QUANTITIES[name]
    except KeyError:
        raise ValueError(
            f'unknown quantity {name!r}: choose one of {", ".join(QUANTITIES)}'
        ) from None


def default_period(quantity_name: str) -> float | None:
    """A quantity's period where nothing declares one: orientation 180 deg (a ridge), else
    None (linear). What data sets and model files made before periods were declared get."""
    return quantity(quantity_name).period


def dataset_period(data: Dataset, quantity_name: str) -> float | None:
    """The period of ``quantity_name``'s label in ``data``: the one its maker declared
    (``--period``, ``Dataset.periods``), else ``default_period``."""
    spec = quantity(quantity_name)
    return data.periods.get(spec.column, spec.period)


def load_labelled(
    path, quantity_name: str, subset: str = 'aliasing'
) -> tuple[np.ndarray, np.ndarray, float | None]:
    """``load_xy``'s inputs and labels, and the label's period (``dataset_period``)."""
    if subset not in SUBSETS:
        raise ValueError(f'unknown subset {subset!r}: choose one of {", ".join(SUBSETS)}')
    column = quantity(quantity_name).column
    data = load_dataset(path)
    require_finite(data, path)
    x = data.displacement.astype(np.float32)
    y = getattr(data, column).astype(np.float64)
    if subset == 'no-aliasing':
        keep = no_aliasing_mask(data, quantity_name)
        x, y = x[keep], y[keep]
    return x, y, dataset_period(data, quantity_name)


def load_xy(path, quantity_name: str, subset: str = 'aliasing') -> tuple[np.ndarray, np.ndarray]:
    """Inputs (N, 2 * n_markers) float32 pixels and labels (N,) float64 in the paper's unit.

    ``subset``: 'aliasing' (every tap) or 'no-aliasing' (``no_aliasing_mask``). Raises
    tactile_common.dataset.DatasetError for a missing or malformed file, and for NaN in the
    displacement (lost markers of an older conversion; the message says how to fill them).
    Lost markers that a converter filled (``extra/n_filled``) train as they are.
    """
    x, y, _ = load_labelled(path, quantity_name, subset)
    return x, y


def _columns(labels):
    """(stimulus, position_mm) from a Dataset or a mapping of label columns."""
    if isinstance(labels, Dataset):
        return np.asarray(labels.stimulus), np.asarray(labels.position_mm)
    return np.asarray(labels['stimulus']), np.asarray(labels['position_mm'])


def aliasing_mask(labels, quantity_name: str | None = None) -> np.ndarray:
    """The aliasing set is every tap, for every quantity: all True."""
    if quantity_name is not None:
        quantity(quantity_name)
    stimulus, _ = _columns(labels)
    return np.ones(stimulus.shape, dtype=bool)


def no_aliasing_mask(labels, quantity_name: str) -> np.ndarray:
    """The paper's no-aliasing subset for ``quantity_name``.

    position, orientation: drop stimulus 9 (flat) and |position| > 10 mm;
    curvature: drop stimuli 1-3 (sharpest) and |position| > 5 mm.
    ``labels`` is a tactile_common Dataset or a mapping with 'stimulus' and 'position_mm'.
    """
    stimulus, position = _columns(labels)
    if quantity(quantity_name).name == 'curvature':
        keep = ~np.isin(stimulus, SHARP_STIMULI)
        return keep & (np.abs(position) <= CURVATURE_POSITION_LIMIT_MM)
    return (stimulus != FLAT_STIMULUS) & (np.abs(position) <= POSITION_LIMIT_MM)

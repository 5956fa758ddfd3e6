"""One rule for a lost marker, shared by every path that makes or reads displacements.

A marker the tracker could not match in a frame (hidden under a sharp edge, merged with a
neighbour, clipped at the rim) gets the displacement a plane fitted (least squares) to its
``NEIGHBOURS`` nearest measured neighbours in the reference lattice puts at its reference
position; with fewer than three, or all on one line, their mean. The skin moves smoothly:
the plane is exact for any linear displacement field, at the rim (where only the inner
neighbours remain) as inside, and equals the neighbours' mean for an interior pin whose
hexagon was measured. Lost markers with no measured marker among their ``CANDIDATES``
nearest are filled in further passes from the values filled before them, from the edge of
a lost patch inwards. On simulated taps its error at the rim is about half the plain
neighbour mean's (docs/marker_tracker.md; whole data sets: benchmarks/lost_markers.py).

The same function fills the live tracker's frames (marker_tracker.tracking),
``images_to_dataset`` and ``mcap_to_dataset``; the data sets they write count the filled
markers per tap in the extra column ``n_filled`` (tactile_common.dataset), and training and
prediction take the filled values as they are. ``neighbour_mean`` is where the tracker
starts looking for a lost marker's detection. numpy only: every package may use it.
"""

from __future__ import annotations

import numpy as np

#: Measured neighbours a lost marker's plane is fitted to (its hexagon when all were seen).
NEIGHBOURS = 6
#: Nearest reference markers searched for them (about two rings).
CANDIDATES = 18
#: Smallest spread of the neighbours' offsets (variance across their narrowest direction, in
#: squared median neighbour spacings) that still fixes a plane; below it the mean is used.
MIN_SPREAD = 0.05


class FillError(ValueError):
    """Lost markers cannot be filled: no marker (or none near a lost patch) was measured."""


def neighbour_table(reference: np.ndarray, k: int = NEIGHBOURS) -> np.ndarray:
    """(n, min(k, n - 1)) indices of each reference marker's nearest other markers, nearest
    first (ties by index)."""
    reference = np.asarray(reference, dtype=np.float64).reshape(-1, 2)
    n = len(reference)
    k = min(k, n - 1)
    distance = np.hypot(*(reference[:, None, :] - reference[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(distance, np.inf)
    return np.argsort(distance, axis=1, kind='stable')[:, :k]


def neighbour_mean(
    displacement: np.ndarray, known: np.ndarray, neighbours: np.ndarray, which: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The mean displacement ((n, 2) rows) of the ``known`` neighbours of markers ``which``:
    (the indices of ``which`` that have a known neighbour, their (m, 2) means)."""
    which = np.asarray(which, dtype=np.intp)
    nb = neighbours[which]
    weight = np.asarray(known, bool)[nb].astype(np.float64)
    total = weight.sum(axis=1)
    has = total > 0
    values = np.where(weight[..., None] > 0, displacement[nb], 0.0)
    mean = values.sum(axis=1)[has] / total[has, None]
    return which[has], mean


def fill_lost(
    displacement: np.ndarray, reference: np.ndarray, lost: np.ndarray | None = None
) -> np.ndarray:
    """``displacement`` (2n flattened x0, y0, ... or (n, 2), px) with the ``lost`` markers'
    values replaced by the rule above; same shape, float64, a copy.

    ``reference``: the (n, 2) reference positions, or a ``Neighbourhood`` of them (faster when
    it is reused). ``lost`` (n,) bool defaults to the markers with a non-finite value. Raises
    FillError when every marker is lost (nothing to fill from).
    """
    around = reference if isinstance(reference, Neighbourhood) else Neighbourhood(reference)
    values = np.array(displacement, dtype=np.float64)
    rows = values.reshape(-1, 2)
    n = len(rows)
    if around.n_markers != n:
        raise ValueError(f'{n} markers but a reference of {around.n_markers}')
    if lost is None:
        lost = ~np.isfinite(rows).all(axis=1)
    known = ~np.asarray(lost, bool).copy()
    if known.all():
        return values
    if not known.any():
        raise FillError(f'all {n} markers are lost: there is nothing to fill them from')
    missing = np.flatnonzero(~known)
    while len(missing):
        idx, estimate = around.plane_estimate(rows, known, missing)
        if not len(idx):
            raise FillError(
                f'{len(missing)} lost markers have no measured marker among their neighbours'
            )
        rows[idx] = estimate
        known[idx] = True
        missing = np.flatnonzero(~known)
    return values


class Neighbourhood:
    """A reference lattice's nearest-marker table and spacing, for ``fill_lost``."""

    def __init__(self, reference: np.ndarray):
        self.reference = np.asarray(reference, dtype=np.float64).reshape(-1, 2)
        self.n_markers = len(self.reference)
        if self.n_markers < 2:
            raise ValueError(f'a reference needs at least 2 markers, got {self.n_markers}')
        self.candidates = neighbour_table(self.reference, CANDIDATES)
        nearest = self.reference[self.candidates[:, 0]] - self.reference
        self.spacing = float(np.median(np.hypot(*nearest.T)))

    def plane_estimate(
        self, rows: np.ndarray, known: np.ndarray, which: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """For markers ``which``: the plane through (or mean of) their nearest ``NEIGHBOURS``
        known candidates, at their reference position; (the indices with a known candidate,
        their (m, 2) estimates)."""
        candidates = self.candidates[which]
        usable = known[candidates]
        usable &= np.cumsum(usable, axis=1) <= NEIGHBOURS
        count = usable.sum(axis=1)
        has = count > 0
        which, candidates, usable, count = which[has], candidates[has], usable[has], count[has]
        weight = usable.astype(np.float64)[..., None]
        offset = (self.reference[candidates] - self.reference[which][:, None]) / self.spacing
        value = np.where(usable[..., None], rows[candidates], 0.0)
        mean = (value * weight).sum(axis=1) / count[:, None]
        centre = (offset * weight).sum(axis=1) / count[:, None]
        spread = offset - centre[:, None]
        covariance = np.einsum('mki,mkj->mij', spread * weight, spread) / count[:, None, None]
        plane = (count >= 3) & (np.linalg.eigvalsh(covariance)[:, 0] > MIN_SPREAD)
        estimate = mean
        if plane.any():
            # least squares value - mean = slope . (offset - centre); at the pin, offset = 0
            cross = np.einsum('mki,mkj->mij', spread * weight, value - mean[:, None])
            slope = np.linalg.solve(covariance[plane] * count[plane, None, None], cross[plane])
            estimate[plane] = mean[plane] - np.einsum('mi,mij->mj', centre[plane], slope)
        return which, estimate

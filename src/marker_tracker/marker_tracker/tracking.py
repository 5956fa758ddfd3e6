"""Identity-keeping marker tracking against a fixed, canonically ordered reference.

Life cycle: the first frame with at least ``n_markers`` detections fixes the
provisional reference set and its canonical order (``ordering``); the next
``reference_frames - 1`` frames are tracked against it and the reference becomes
the per-marker mean position over those frames (no-contact frames: the sensor
must not touch anything then). From then on every frame is matched one-to-one:

- Prediction: a tracked marker is expected where it was last seen; a lost one
  where its reference neighbours' mean displacement puts it, so a marker that
  disappears during a press is re-acquired where the press moved it.
- Assignment: minimum-total-distance one-to-one matching
  (``scipy.optimize.linear_sum_assignment``) between predictions and
  detections, gated by ``max_jump`` (a fraction of the reference marker
  spacing): a pair farther apart is never matched, so a marker can be lost but
  never stolen by a far detection. Among gated matchings the one with the most
  pairs wins, then the smallest total distance.
- Consistency: a tracked marker whose pass-1 motion differs from its
  neighbours' median motion by more than ``CONSISTENCY`` spacings is unmatched
  before the later passes: the skin moves smoothly, and a pin matched to its
  neighbour's detection moves about a spacing unlike its neighbours. Lost for a
  frame beats swapped.
- Further passes (up to 3): markers still unmatched are offered the unused
  detections, predicted from the displacement their neighbours were just
  matched with, so a press that moves markers further than the gate within one
  frame is followed from its edge inwards.
- Unmatched markers keep their last position and are flagged untracked.

Displacement = position - reference, flattened x0, y0, x1, y1, ... in pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from .ordering import canonical_order, nearest_neighbour_distances

#: A tracked marker whose frame-to-frame motion differs from its neighbours' median motion by
#: more than this many marker spacings is unmatched as a likely swap.
CONSISTENCY = 0.35

#: Cost of a gated-out pair; large enough that any extra valid pair outweighs all distances.
_FORBIDDEN = 1e9


def assign(
    predicted: np.ndarray, detections: np.ndarray, gate: float
) -> tuple[np.ndarray, np.ndarray]:
    """One-to-one gated matching: (marker indices, detection indices), every pair within
    ``gate``."""
    if len(predicted) == 0 or len(detections) == 0:
        return np.empty(0, np.int64), np.empty(0, np.int64)
    cost = cdist(predicted, detections)
    cost[cost > gate] = _FORBIDDEN
    rows, cols = linear_sum_assignment(cost)
    ok = cost[rows, cols] < _FORBIDDEN
    return rows[ok], cols[ok]


@dataclass
class TrackResult:
    """The tracker's view of one frame."""

    #: 'waiting' (no reference yet), 'building' (averaging the reference) or 'tracking'.
    state: str
    n_detected: int
    #: (n, 2) marker positions in px (last known for untracked markers); None while waiting.
    positions: np.ndarray | None = None
    #: (n,) True where the marker was matched in this frame.
    tracked: np.ndarray | None = None
    #: (2n,) x0, y0, x1, y1, ... positions minus reference, px; None until the reference is fixed.
    displacement: np.ndarray | None = None
    message: str = ''

    @property
    def n_tracked(self) -> int:
        return 0 if self.tracked is None else int(self.tracked.sum())


class MarkerTracker:
    """Keeps marker identities frame to frame; see the module docstring."""

    def __init__(
        self,
        n_markers: int = 127,
        reference_frames: int = 5,
        max_jump: float = 0.5,
        start_angle_deg: float = 0.0,
        centre_hint: tuple[float, float] | None = None,
    ):
        if n_markers < 2:
            raise ValueError(f'n_markers must be >= 2, got {n_markers}')
        if reference_frames < 1:
            raise ValueError(f'reference_frames must be >= 1, got {reference_frames}')
        if not (0.0 < max_jump <= 2.0):
            raise ValueError(f'max_jump must be in (0, 2] marker spacings, got {max_jump}')
        self.n_markers = n_markers
        self.reference_frames = reference_frames
        self.max_jump = max_jump
        self.start_angle_deg = start_angle_deg
        self.centre_hint = centre_hint
        self.reset()

    def reset(self) -> None:
        """Forget the reference; the next frames build a new one."""
        self.reference = None
        self.positions = None
        self.tracked = None
        self.spacing = None
        self._neighbours = None
        self._sum = None
        self._count = None
        self._frames_in_reference = 0

    @property
    def reference_ready(self) -> bool:
        return self.reference is not None and self._sum is None

    @property
    def gate(self) -> float:
        return self.max_jump * self.spacing

    def _start_reference(self, detections: np.ndarray) -> None:
        order = canonical_order(detections, self.n_markers, self.start_angle_deg, self.centre_hint)
        self.positions = detections[order].copy()
        self.tracked = np.ones(self.n_markers, bool)
        self._fix_reference(self.positions.copy())
        self._frames_in_reference = 1
        if self.reference_frames > 1:
            self._sum = self.positions.copy()
            self._count = np.ones(self.n_markers)

    def _fix_reference(self, reference: np.ndarray) -> None:
        self.reference = reference
        self.spacing = float(np.median(nearest_neighbour_distances(reference)))
        k = min(7, self.n_markers)
        _, neighbours = cKDTree(reference).query(reference, k=k)
        self._neighbours = neighbours[:, 1:]

    def _neighbour_prediction(self, positions: np.ndarray, known: np.ndarray, which: np.ndarray):
        """Predicted positions of markers ``which`` from the mean displacement of their ``known``
        reference neighbours: (indices that have such neighbours, their predicted positions)."""
        displacement = positions - self.reference
        nb = self._neighbours[which]
        weight = known[nb].astype(np.float64)
        total = weight.sum(axis=1)
        has = total > 0
        mean = (displacement[nb] * weight[..., None]).sum(axis=1)[has] / total[has, None]
        return which[has], self.reference[which[has]] + mean

    def _match(self, detections: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Gated one-to-one matching of markers to detections, in passes.

        Pass 1 predicts tracked markers at their last position and lost ones from
        their neighbours' last displacement, then drops inconsistent moves
        (``_consistent``). Later passes (up to 3) offer the still unmatched
        markers the unused detections, predicted from the displacement their
        neighbours were just matched with, so a press that moves markers further
        than the gate in one frame is followed from its edge inwards.
        """
        predicted = self.positions.copy()
        lost = np.flatnonzero(~self.tracked)
        if len(lost) and self.tracked.any():
            idx, guess = self._neighbour_prediction(self.positions, self.tracked, lost)
            predicted[idx] = guess
        rows, cols = self._consistent(*assign(predicted, detections, self.gate), detections)
        matched = np.zeros(self.n_markers, bool)
        matched[rows] = True
        current = self.positions.copy()
        current[rows] = detections[cols]
        used = np.zeros(len(detections), bool)
        used[cols] = True
        for _ in range(3):
            missing = np.flatnonzero(~matched)
            if not len(missing) or used.all():
                break
            idx, guess = self._neighbour_prediction(current, matched, missing)
            free = np.flatnonzero(~used)
            r, c = assign(guess, detections[free], self.gate)
            if not len(r):
                break
            markers, found = idx[r], free[c]
            matched[markers], used[found] = True, True
            current[markers] = detections[found]
            rows, cols = np.concatenate([rows, markers]), np.concatenate([cols, found])
        return rows, cols

    def _consistent(self, rows: np.ndarray, cols: np.ndarray, detections: np.ndarray):
        """Drop pass-1 matches of tracked markers that moved unlike their neighbours.

        The skin moves smoothly: neighbouring pins move nearly alike within a
        frame. A marker matched to a neighbour's detection moves about a pin
        spacing unlike its neighbours; such a match is undone (the later passes
        may re-match the marker from its neighbours' displacement) rather than
        risking a swapped identity. Only markers tracked in the previous frame
        are judged: their motion is comparable with their neighbours'.
        """
        judged = self.tracked[rows]
        if judged.sum() < 2:
            return rows, cols
        motion = np.full((self.n_markers, 2), np.nan)
        motion[rows[judged]] = detections[cols[judged]] - self.positions[rows[judged]]
        mine = motion[rows[judged]]
        around = motion[self._neighbours[rows[judged]]]  # (m, k, 2), NaN = not a judged neighbour
        count = (~np.isnan(around[..., 0])).sum(axis=1)
        ordered = np.sort(around, axis=1)  # NaN sorts last
        low = np.maximum((count - 1) // 2, 0)[:, None, None]
        high = np.maximum(count // 2, 0)[:, None, None]
        median = (
            0.5
            * (np.take_along_axis(ordered, low, 1) + np.take_along_axis(ordered, high, 1))[:, 0]
        )
        deviation = np.hypot(*(mine - median).T)
        keep = np.ones(len(rows), bool)
        keep[np.flatnonzero(judged)] = (count == 0) | (deviation <= CONSISTENCY * self.spacing)
        return rows[keep], cols[keep]

    def update(self, detections: np.ndarray) -> TrackResult:
        """Match one frame's detections ((M, 2) px) and return the markers' state."""
        detections = np.asarray(detections, dtype=np.float64).reshape(-1, 2)
        detections = detections[np.isfinite(detections).all(axis=1)]
        if self.reference is None:
            if len(detections) < self.n_markers:
                return TrackResult(
                    'waiting',
                    len(detections),
                    message=f'waiting for a reference: found {len(detections)} of '
                    f'{self.n_markers} markers',
                )
            self._start_reference(detections)
            return self._result(len(detections))
        rows, cols = self._match(detections)
        self.tracked = np.zeros(self.n_markers, bool)
        self.tracked[rows] = True
        self.positions[rows] = detections[cols]
        if self._sum is not None:
            self._sum[rows] += detections[cols]
            self._count[rows] += 1
            self._frames_in_reference += 1
            if self._frames_in_reference >= self.reference_frames:
                self._fix_reference(self._sum / self._count[:, None])
                self._sum = self._count = None
        return self._result(len(detections))

    def _result(self, n_detected: int) -> TrackResult:
        if not self.reference_ready:
            return TrackResult(
                'building',
                n_detected,
                self.positions.copy(),
                self.tracked.copy(),
                message=f'building the reference: frame {self._frames_in_reference} '
                f'of {self.reference_frames}',
            )
        displacement = (self.positions - self.reference).reshape(-1)
        return TrackResult(
            'tracking', n_detected, self.positions.copy(), self.tracked.copy(), displacement
        )

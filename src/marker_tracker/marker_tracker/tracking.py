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
- Unmatched markers are flagged untracked and filled by the project's one rule for a lost
  marker (``tactile_common.lost_markers.fill_lost``): their displacement from the reference
  is what a plane through their nearest measured reference neighbours' displacements puts
  there. ``filled`` says which.

Displacement = position - reference, flattened x0, y0, x1, y1, ... in pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist
from tactile_common.lost_markers import (
    Neighbourhood,
    fill_lost,
    neighbour_mean,
    neighbour_table,
)

from .ordering import canonical_order, lattice_defect, nearest_neighbour_distances

#: A tracked marker whose frame-to-frame motion differs from its neighbours' median motion by
#: more than this many marker spacings is unmatched as a likely swap.
CONSISTENCY = 0.35

#: A reference frame whose markers sit farther than this many spacings from the first
#: reference frame's is refused: the tip moved or touched while the reference was taken.
REFERENCE_TOLERANCE = 0.25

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


class Lattice:
    """A fixed reference marker set with its spacing and neighbours: what matching needs.

    ``match`` is the gated, neighbour-consistent, multi-pass assignment shared
    by frame-to-frame tracking (``MarkerTracker``) and single-frame
    correspondence (``correspondence``).
    """

    def __init__(self, reference: np.ndarray):
        self.reference = np.asarray(reference, dtype=np.float64)
        self.n_markers = len(self.reference)
        self.spacing = float(np.median(nearest_neighbour_distances(self.reference)))
        self.neighbours = neighbour_table(self.reference)
        self.neighbourhood = Neighbourhood(self.reference)

    def neighbour_prediction(
        self, positions: np.ndarray, base: np.ndarray, known: np.ndarray, which: np.ndarray
    ):
        """Predicted positions of markers ``which``: their ``base`` plus the mean displacement
        (positions - base) of their ``known`` neighbours (``lost_markers.neighbour_mean``);
        (indices that have such neighbours, their predicted positions)."""
        idx, mean = neighbour_mean(positions - base, known, self.neighbours, which)
        return idx, base[idx] + mean

    def fill(self, displacement: np.ndarray, lost: np.ndarray | None = None) -> np.ndarray:
        """``displacement`` from this reference with its lost markers filled by the one rule
        (``lost_markers.fill_lost``; ``lost`` defaults to the non-finite ones)."""
        return fill_lost(displacement, self.neighbourhood, lost)

    def match(
        self,
        previous: np.ndarray,
        known: np.ndarray,
        base: np.ndarray,
        detections: np.ndarray,
        gate: float,
        first_gate: float | None = None,
        passes: int = 3,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Gated one-to-one matching of markers to detections, in passes.

        ``previous`` are where the markers were (``known`` where measured), ``base``
        where they are with no local motion (the reference when tracking, the
        globally moved reference for a single frame). Pass 1 predicts known
        markers at ``previous`` and the others from their neighbours' displacement
        from ``base``, then drops inconsistent moves (``consistent``). Later
        passes (up to 3) offer the still unmatched markers the unused detections,
        predicted from the displacement their neighbours were just matched with,
        so motion beyond the gate is followed from its edge inwards. ``first_gate``
        (default ``gate``) narrows pass 1, so that only small moves are taken
        before the neighbours' displacement predicts the larger ones; ``passes``
        bounds the later passes.
        """
        predicted = previous.copy()
        lost = np.flatnonzero(~known)
        if len(lost) and known.any():
            idx, guess = self.neighbour_prediction(previous, base, known, lost)
            predicted[idx] = guess
        first = gate if first_gate is None else first_gate
        rows, cols = self.consistent(
            *assign(predicted, detections, first), previous, known, detections
        )
        matched = np.zeros(self.n_markers, bool)
        matched[rows] = True
        current = previous.copy()
        current[rows] = detections[cols]
        used = np.zeros(len(detections), bool)
        used[cols] = True
        for _ in range(passes):
            missing = np.flatnonzero(~matched)
            if not len(missing) or used.all():
                break
            idx, guess = self.neighbour_prediction(current, base, matched, missing)
            free = np.flatnonzero(~used)
            r, c = assign(guess, detections[free], gate)
            if not len(r):
                break
            markers, found = idx[r], free[c]
            matched[markers], used[found] = True, True
            current[markers] = detections[found]
            rows, cols = np.concatenate([rows, markers]), np.concatenate([cols, found])
        return rows, cols

    def consistent(
        self,
        rows: np.ndarray,
        cols: np.ndarray,
        previous: np.ndarray,
        known: np.ndarray,
        detections: np.ndarray,
    ):
        """Drop matches of known markers that moved unlike their neighbours.

        The skin moves smoothly: neighbouring pins move nearly alike. A marker
        matched to a neighbour's detection moves about a pin spacing unlike its
        neighbours; such a match is undone (the later passes may re-match the
        marker from its neighbours' displacement) rather than risking a swapped
        identity. Only ``known`` markers are judged: their motion is comparable
        with their neighbours'.
        """
        judged = known[rows]
        if judged.sum() < 2:
            return rows, cols
        motion = np.full((self.n_markers, 2), np.nan)
        motion[rows[judged]] = detections[cols[judged]] - previous[rows[judged]]
        mine = motion[rows[judged]]
        around = motion[self.neighbours[rows[judged]]]  # (m, k, 2), NaN = not a judged neighbour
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


@dataclass
class TrackResult:
    """The tracker's view of one frame."""

    #: 'waiting' (no reference yet), 'building' (averaging the reference) or 'tracking'.
    state: str
    n_detected: int
    #: (n, 2) marker positions in px (filled by the lost-marker rule for untracked markers);
    #: None while waiting.
    positions: np.ndarray | None = None
    #: (n,) True where the marker was matched in this frame.
    tracked: np.ndarray | None = None
    #: (2n,) x0, y0, x1, y1, ... positions minus reference, px; None until the reference is fixed.
    displacement: np.ndarray | None = None
    message: str = ''
    #: (n,) True where the position came from the lost-marker rule (untracked, and some
    #: marker was tracked to fill it from).
    filled: np.ndarray | None = None

    @property
    def n_tracked(self) -> int:
        return 0 if self.tracked is None else int(self.tracked.sum())

    @property
    def n_filled(self) -> int:
        return 0 if self.filled is None else int(self.filled.sum())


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
        #: Refused reference attempts by reason ('not_a_lattice', 'moved').
        self.reference_rejections: dict[str, int] = {}
        self.reset()

    def reset(self) -> None:
        """Forget the reference; the next frames build a new one."""
        self.lattice = None
        self.positions = None
        self.tracked = None
        self.filled = None
        self._first = None
        self._sum = None
        self._frames_in_reference = 0

    @property
    def reference(self) -> np.ndarray | None:
        return None if self.lattice is None else self.lattice.reference

    @property
    def spacing(self) -> float | None:
        return None if self.lattice is None else self.lattice.spacing

    @property
    def reference_ready(self) -> bool:
        return self.lattice is not None and self._sum is None

    @property
    def gate(self) -> float:
        return self.max_jump * self.spacing

    def _refuse(self, reason: str, message: str, n_detected: int) -> TrackResult:
        self.reference_rejections[reason] = self.reference_rejections.get(reason, 0) + 1
        self.reset()
        return TrackResult('waiting', n_detected, message=f'waiting for a reference: {message}')

    def _start_reference(self, detections: np.ndarray) -> TrackResult | None:
        """Start the reference from one frame; a 'waiting' result when it is no pin lattice."""
        order = canonical_order(detections, self.n_markers, self.start_angle_deg, self.centre_hint)
        candidate = detections[order]
        defect = lattice_defect(candidate)
        if defect is not None:
            return self._refuse(
                'not_a_lattice',
                f'the {len(detections)} detections do not form the {self.n_markers}-marker '
                f'lattice ({defect})',
                len(detections),
            )
        self.positions = candidate.copy()
        self.tracked = np.ones(self.n_markers, bool)
        self.filled = np.zeros(self.n_markers, bool)
        self.lattice = Lattice(candidate)
        self._frames_in_reference = 1
        if self.reference_frames > 1:
            self._first = candidate
            self._sum = candidate.copy()
        return None

    def update(self, detections: np.ndarray) -> TrackResult:
        """Match one frame's detections ((M, 2) px) and return the markers' state."""
        detections = np.asarray(detections, dtype=np.float64).reshape(-1, 2)
        detections = detections[np.isfinite(detections).all(axis=1)]
        if self.lattice is None:
            if len(detections) < self.n_markers:
                return TrackResult(
                    'waiting',
                    len(detections),
                    message=f'waiting for a reference: found {len(detections)} of '
                    f'{self.n_markers} markers',
                )
            refused = self._start_reference(detections)
            return refused or self._result(len(detections))
        rows, cols = self.lattice.match(
            self.positions, self.tracked, self.reference, detections, self.gate
        )
        if self._sum is not None:
            return self._add_reference_frame(rows, cols, detections)
        self._set_matches(rows, cols, detections)
        return self._result(len(detections))

    def _set_matches(self, rows: np.ndarray, cols: np.ndarray, detections: np.ndarray) -> None:
        """Take the matched detections; fill the lost markers from them by the one rule (with
        nothing matched they stay where they were, unfilled)."""
        self.tracked = np.zeros(self.n_markers, bool)
        self.tracked[rows] = True
        self.positions[rows] = detections[cols]
        self.filled = np.zeros(self.n_markers, bool)
        if len(rows) and len(rows) < self.n_markers:
            self.filled = ~self.tracked
            displacement = self.lattice.fill(self.positions - self.reference, self.filled)
            self.positions[self.filled] = self.reference[self.filled] + displacement[self.filled]

    def _add_reference_frame(self, rows, cols, detections) -> TrackResult:
        """Average one more no-contact frame into the reference, or refuse the whole set."""
        moved = np.full(self.n_markers, np.inf)
        moved[rows] = np.hypot(*(detections[cols] - self._first[rows]).T) / self.spacing
        frame = self._frames_in_reference + 1
        if len(rows) < self.n_markers:
            return self._refuse(
                'moved',
                f'reference frame {frame} of {self.reference_frames} matched only '
                f'{len(rows)} of {self.n_markers} markers of the first (the tip must be still '
                'and out of contact); starting again',
                len(detections),
            )
        if moved.max() > REFERENCE_TOLERANCE:
            return self._refuse(
                'moved',
                f'in reference frame {frame} of {self.reference_frames}, '
                f'{int((moved > REFERENCE_TOLERANCE).sum())} markers moved more than '
                f'{REFERENCE_TOLERANCE} spacings (up to {moved.max():.2f}; the tip must be '
                'still and out of contact); starting again',
                len(detections),
            )
        self._set_matches(rows, cols, detections)
        self._sum[rows] += detections[cols]
        self._frames_in_reference = frame
        if frame >= self.reference_frames:
            self.lattice = Lattice(self._sum / frame)
            self._sum = self._first = None
        return self._result(len(detections))

    def relocate(self, detections: np.ndarray, matcher) -> TrackResult:
        """Match a frame that comes after a gap straight to the reference (``matcher``: a
        ``correspondence.ReferenceMatcher`` for this tracker's reference). Lost markers are
        filled by the one rule, as in ``update``."""
        if not self.reference_ready:
            return self.update(detections)
        detections = np.asarray(detections, dtype=np.float64).reshape(-1, 2)
        detections = detections[np.isfinite(detections).all(axis=1)]
        found = matcher.match(detections)
        self.positions = found.predicted.copy()
        self._set_matches(found.rows, found.cols, detections)
        return self._result(len(detections))

    def _result(self, n_detected: int) -> TrackResult:
        if not self.reference_ready:
            return TrackResult(
                'building',
                n_detected,
                self.positions.copy(),
                self.tracked.copy(),
                filled=self.filled.copy(),
                message=f'building the reference: frame {self._frames_in_reference} '
                f'of {self.reference_frames}',
            )
        displacement = (self.positions - self.reference).reshape(-1)
        return TrackResult(
            'tracking',
            n_detected,
            self.positions.copy(),
            self.tracked.copy(),
            displacement,
            filled=self.filled.copy(),
        )

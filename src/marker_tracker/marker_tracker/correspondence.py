"""Correspondence of one isolated frame's detections with the reference markers.

Frame-to-frame tracking relies on small motion between frames. A tap frame
matched straight to the no-contact reference (a folder of tap images, a camera
that dropped frames) can have the whole skin shifted by more than a marker
spacing and rotated about the tip axis, where gated nearest-neighbour matching
loses markers or pairs a marker with its neighbour's detection. Coarse to fine:

1. Rotation: the hexagonal lattice's orientation is the phase of the mean of
   exp(6i * angle) over the neighbour edges, in the reference and in the frame;
   their difference is the skin's rotation (unambiguous within +-30 deg; edges do
   not depend on the shift, so rotation and shift are found apart).
2. Shift: with about as many detections as markers, the centroids' difference
   (a press that spreads the lattice moves the centroid little). Otherwise, or
   when that placement leaves markers and detections unpaired, every (rotated
   reference marker, detection) offset within ``max_shift`` votes in a 2-D
   histogram of a quarter spacing, smoothed over 3 x 3 bins. The peak fixes the
   shift up to a lattice vector (the lattice is periodic inside); the peak plus
   lattice vectors are ranked by the reference markers and detections they
   pair both ways within the gate (a placement one lattice vector off loses a
   side of the pin hexagon and the rim, whose spacing the dome compresses).
   Up to four placements go through steps 3-5; the one that matches the most
   markers wins, and a runner-up within ``min_margin`` markers of it makes the
   frame ambiguous: refused whole (every marker lost) rather than guessed.
3. An affine fit (least squares) to the mutual, unambiguous nearest detections
   within the gate, three times: it takes up the global part of a press (a
   flat stimulus spreads the whole lattice outwards).
4. Local motion (a press): the tracker's gated one-to-one assignment with its
   neighbour-consistency check and further passes (``tracking.Lattice.match``)
   from the affinely moved reference, pass 1 narrowed to 0.3 spacings.
5. Verification (again when it changed something): every marker predicted from
   its matched neighbours' displacement (itself left out), assigned once more,
   consistency-checked, and a pair kept only when no other detection is nearly
   as close, no other marker's prediction is closer to its detection, and two
   matched neighbours moved alike (a lone pair among lost markers, where pins
   merged under a sharp edge, has nothing to confirm it).

Unmatched markers are reported lost; none is ever placed where no detection is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from .ordering import NEIGHBOUR_FACTOR
from .tracking import CONSISTENCY, Lattice, assign

#: Placements tried at most, and how many pairs below the best-scoring one a placement may
#: score and still be tried.
_TRIES = 4
_SCORE_SPAN = 40
#: A placement that leaves at most this many markers and detections unpaired is taken at once.
_COMPLETE = 2
#: Pass 1 from the affinely moved reference takes only moves up to this many spacings, and up to
#: ``_PASSES`` passes follow a press inwards from its edge: a region pushed about half a spacing
#: would otherwise take its inner neighbours' detections, consistently, so no check sees it.
_FIRST_GATE = 0.3
_PASSES = 8
#: Only unambiguous pairs (nearest detection nearer than this fraction of the second nearest)
#: enter the affine fit, so a region pushed half a spacing cannot drag the fit after it.
_RATIO = 0.5
#: A final pair is kept only when its detection is nearer than this fraction of the distance to
#: any other detection: a pin between its own blob and a stray one is lost, not guessed.
_CLEAR = 0.6
#: Matched neighbours that must move alike for a final pair to stand.
_SUPPORT = 2
#: Histogram bin of the shift vote, in marker spacings.
_BIN = 0.25


def hex_phase(points: np.ndarray) -> complex:
    """Mean of exp(6i * angle) over the neighbour edges: the lattice orientation times 6."""
    if len(points) < 3:
        return 0j
    k = min(7, len(points))
    distances, neighbours = cKDTree(points).query(points, k=k)
    nn = distances[:, 1]
    edges = points[neighbours[:, 1:]] - points[:, None, :]
    linked = distances[:, 1:] < NEIGHBOUR_FACTOR * nn[:, None]
    angles = np.arctan2(edges[..., 1], edges[..., 0])[linked]
    return complex(np.mean(np.exp(6j * angles))) if angles.size else 0j


def rotation_matrix(angle: float) -> np.ndarray:
    """2-D rotation by ``angle`` rad in image coordinates (applied as points @ matrix.T)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s], [s, c]])


def rigid_fit(source: np.ndarray, target: np.ndarray) -> tuple[float, np.ndarray]:
    """Least-squares rotation angle and translation taking ``source`` onto ``target`` (Kabsch)."""
    cs, ct = source.mean(axis=0), target.mean(axis=0)
    a, b = source - cs, target - ct
    angle = float(np.arctan2((a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]).sum(), (a * b).sum()))
    return angle, ct - cs @ rotation_matrix(angle).T


@dataclass
class Correspondence:
    """One frame's markers matched to the reference."""

    #: Marker indices and the indices of their detections (one-to-one).
    rows: np.ndarray
    cols: np.ndarray
    #: (n, 2) where each marker is: its detection when matched, else where the skin's rigid
    #: motion and its matched neighbours put it (an estimate, not a measurement).
    predicted: np.ndarray
    #: The skin's global motion: rotation (deg) and shift of the centroid (px).
    rotation_deg: float
    shift_px: np.ndarray
    #: Empty, or why the frame was refused.
    message: str = ''

    @property
    def matched(self) -> np.ndarray:
        """(n,) True where the marker was matched."""
        out = np.zeros(len(self.predicted), bool)
        out[self.rows] = True
        return out

    def positions(self, detections: np.ndarray) -> np.ndarray:
        """(n, 2) matched detections, NaN for lost markers."""
        out = np.full(self.predicted.shape, np.nan)
        out[self.rows] = np.asarray(detections, dtype=np.float64)[self.cols]
        return out


class ReferenceMatcher:
    """Matches single frames to a reference marker set; see the module docstring.

    ``max_shift`` bounds the whole-skin shift (marker spacings), ``max_rotation_deg`` its
    rotation about the tip axis (at most 30: the lattice repeats every 60 deg), ``gate`` the
    local motion per assignment pass (spacings, as the tracker's ``max_jump``); a frame whose
    best placement of the lattice pairs fewer than ``min_margin`` more markers and detections
    than the runner-up is refused as ambiguous.
    """

    def __init__(
        self,
        reference: np.ndarray | Lattice,
        max_shift: float = 2.0,
        max_rotation_deg: float = 15.0,
        gate: float = 0.5,
        min_margin: int = 4,
    ):
        self.lattice = reference if isinstance(reference, Lattice) else Lattice(reference)
        if not (0.0 < max_shift <= 5.0):
            raise ValueError(f'max_shift must be in (0, 5] marker spacings, got {max_shift}')
        if not (0.0 <= max_rotation_deg <= 30.0):
            raise ValueError(f'max_rotation_deg must be in [0, 30], got {max_rotation_deg}')
        if not (0.0 < gate <= 2.0):
            raise ValueError(f'gate must be in (0, 2] marker spacings, got {gate}')
        self.max_shift = max_shift
        self.max_rotation = np.deg2rad(max_rotation_deg)
        self.gate = gate
        reference = self.lattice.reference
        self._centroid = reference.mean(axis=0)
        self._centred = reference - self._centroid
        self._phase = hex_phase(reference)
        spacing = self.lattice.spacing
        self._bin = _BIN * spacing
        self._limit = (max_shift + 0.5) * spacing
        self._bins = int(np.ceil(2 * self._limit / self._bin)) + 1
        self._shift_limit = max_shift * spacing + self._bin
        self.min_margin = min_margin
        centre = int(np.argmin(np.hypot(*self._centred.T)))
        edges = reference[self.lattice.neighbours[centre]] - reference[centre]
        edges = edges[np.hypot(*edges.T) < NEIGHBOUR_FACTOR * spacing]
        angles = np.degrees(np.arctan2(edges[:, 1], edges[:, 0]))
        first = edges[np.argmin(np.abs(angles))]
        second = edges[np.argmin(np.abs((angles - 60.0 + 180.0) % 360.0 - 180.0))]
        steps = [(a, b) for a in range(-3, 4) for b in range(-3, 4) if abs(a + b) <= 3]
        #: Lattice vectors (hex distance <= 3) near the centre pin: the shift's ambiguity.
        self._lattice_vectors = np.array([a * first + b * second for a, b in steps])

    def _moved(self, angle: float, shift: np.ndarray) -> np.ndarray:
        return self._centroid + self._centred @ rotation_matrix(angle).T + shift

    def _refused(self, message: str) -> Correspondence:
        empty = np.empty(0, np.int64)
        return Correspondence(
            empty, empty, self.lattice.reference.copy(), 0.0, np.zeros(2), message
        )

    def rotation(self, detections: np.ndarray) -> float | str:
        """The skin's rotation (rad) from the lattice orientation, or why there is none."""
        phase = hex_phase(detections)
        if abs(phase) < 1e-3 or abs(self._phase) < 1e-3:
            return 'the detections show no hexagonal lattice'
        angle = float(np.angle(phase * np.conj(self._phase))) / 6.0
        if abs(angle) > self.max_rotation:
            return (
                f'the lattice is rotated {np.rad2deg(angle):.1f} deg, more than '
                f'{np.rad2deg(self.max_rotation):g}'
            )
        return angle

    def shifts(self, angle: float, detections: np.ndarray) -> np.ndarray | str:
        """The likeliest whole-skin shifts (px) for rotation ``angle``, best first; or why none."""
        rotated = self._moved(angle, np.zeros(2))
        offsets = (detections[None, :, :] - rotated[:, None, :]).reshape(-1, 2)
        offsets = offsets[(np.abs(offsets) < self._limit).all(axis=1)]
        if not len(offsets):
            return 'no detection lies within max_shift of the reference'
        cells = np.floor((offsets + self._limit) / self._bin).astype(np.intp)
        votes = np.bincount(cells[:, 1] * self._bins + cells[:, 0], minlength=self._bins**2)
        votes = votes[: self._bins**2].reshape(self._bins, self._bins).astype(np.float64)
        padded = np.pad(votes, 1)
        smooth = sum(
            padded[1 + dy : 1 + dy + self._bins, 1 + dx : 1 + dx + self._bins]
            for dy in (-1, 0, 1)
            for dx in (-1, 0, 1)
        )
        row, col = np.unravel_index(int(np.argmax(smooth)), smooth.shape)
        peak = (np.array([col, row]) + 0.5) * self._bin - self._limit
        near = offsets[np.hypot(*(offsets - peak).T) <= 1.5 * self._bin]
        peak = np.median(near, axis=0)
        # The peak fixes the shift up to a lattice vector; the placement that pairs the most
        # reference markers and detections both ways (the lattice's edge decides) wins.
        candidates = peak + self._lattice_vectors @ rotation_matrix(angle).T
        candidates = candidates[np.hypot(*candidates.T) <= self._shift_limit]
        if not len(candidates):
            return 'the skin shifted more than max_shift'
        score = self._placement_score(rotated, candidates, detections)
        order = np.argsort(score, kind='stable')[::-1]
        keep = score[order] >= score[order[0]] - _SCORE_SPAN
        return candidates[order[keep][:_TRIES]]

    def _placement_score(self, rotated, candidates, detections) -> np.ndarray:
        """For each candidate shift: reference markers with a detection within the gate plus
        detections with a reference marker within it."""
        gate = self.gate * self.lattice.spacing
        count = len(candidates)
        forward = cKDTree(detections).query(
            (rotated[None] + candidates[:, None]).reshape(-1, 2), distance_upper_bound=gate
        )[0]
        backward = cKDTree(rotated).query(
            (detections[None] - candidates[:, None]).reshape(-1, 2), distance_upper_bound=gate
        )[0]
        return np.isfinite(forward).reshape(count, -1).sum(axis=1) + np.isfinite(backward).reshape(
            count, -1
        ).sum(axis=1)

    def _fine(self, angle: float, shift: np.ndarray, detections: np.ndarray):
        """Affine refit from one rigid placement, then the local passes: (rows, cols, predicted).

        The affine fit (least squares over mutual nearest pairs within the gate, three times)
        takes up the part of a press that is global, such as a flat stimulus spreading the whole
        lattice outwards, which a rigid motion leaves as large local moves.
        """
        spacing = self.lattice.spacing
        reference = self.lattice.reference
        design = np.column_stack([reference, np.ones(len(reference))])
        predicted = self._moved(angle, shift)
        markers = np.arange(len(reference))
        for _ in range(3):
            distance = cdist(predicted, detections)
            nearest = distance.argmin(axis=1)
            two = np.partition(distance, 1, axis=1)[:, :2] if distance.shape[1] > 1 else None
            first = distance[markers, nearest]
            close = (first < self.gate * spacing) & (distance.argmin(axis=0)[nearest] == markers)
            if two is not None:
                close &= first < _RATIO * two[:, 1]
            if close.sum() < 6:
                break
            rows = design[close]
            try:
                transform = np.linalg.solve(rows.T @ rows, rows.T @ detections[nearest[close]])
            except np.linalg.LinAlgError:  # the pairs lie on a line: keep the rigid placement
                break
            predicted = design @ transform
        known = np.ones(self.lattice.n_markers, bool)
        rows, cols = self.lattice.match(
            predicted,
            known,
            predicted,
            detections,
            self.gate * spacing,
            first_gate=_FIRST_GATE * spacing,
            passes=_PASSES,
        )
        for _ in range(2):
            before = dict(zip(rows.tolist(), cols.tolist(), strict=True))
            rows, cols = self._verify(rows, cols, predicted, detections)
            if dict(zip(rows.tolist(), cols.tolist(), strict=True)) == before:
                break  # nothing changed: a second round would not either
        return rows, cols, predicted, shift

    def _verify(self, rows, cols, predicted, detections):
        """Check every pair against its neighbours: each marker predicted from their matched
        displacement (leaving itself out), the assignment made again. A pin the affine fit
        placed between its own blob and a stray one (glare at the rim) then takes its own."""
        spacing = self.lattice.spacing
        known = np.ones(self.lattice.n_markers, bool)
        matched = np.zeros(self.lattice.n_markers, bool)
        matched[rows] = True
        estimate = predicted.copy()
        estimate[rows] = detections[cols]
        which, local = self.lattice.neighbour_prediction(
            estimate, predicted, matched, np.arange(self.lattice.n_markers)
        )
        around = predicted.copy()
        around[which] = local
        rows, cols = self.lattice.consistent(
            *assign(around, detections, self.gate * spacing), around, known, detections
        )
        if len(rows) and len(detections) > 1:
            distance = cdist(around[rows], detections)
            own = distance[np.arange(len(rows)), cols]
            distance[np.arange(len(rows)), cols] = np.inf
            clear = own < _CLEAR * distance.min(axis=1)
            # and no other marker's prediction (matched or lost) is nearer to the detection
            claim = cdist(detections[cols], around).argmin(axis=1)
            clear &= claim == rows
            rows, cols = rows[clear], cols[clear]
        return self._supported(rows, cols, around, detections)

    def _supported(self, rows, cols, around, detections):
        """Keep pairs with at least ``_SUPPORT`` matched neighbours that moved alike (within the
        consistency tolerance): where the neighbours are lost (markers merged under a sharp
        edge) a lone pair has nothing to confirm it and may be a neighbour's blob."""
        tolerance = CONSISTENCY * self.lattice.spacing
        for _ in range(3):
            motion = np.full((self.lattice.n_markers, 2), np.nan)
            motion[rows] = detections[cols] - around[rows]
            around_motion = motion[self.lattice.neighbours[rows]]
            agree = np.hypot(*(around_motion - motion[rows][:, None, :]).transpose(2, 0, 1))
            keep = (agree <= tolerance).sum(axis=1) >= _SUPPORT
            if keep.all():
                break
            rows, cols = rows[keep], cols[keep]
        return rows, cols

    def match(self, detections: np.ndarray) -> Correspondence:
        """Match one frame's detections ((M, 2) px; non-finite rows are ignored) to the
        reference markers; ``cols`` index the detections as given."""
        detections = np.asarray(detections, dtype=np.float64).reshape(-1, 2)
        given = np.flatnonzero(np.isfinite(detections).all(axis=1))
        detections = detections[given]
        if len(detections) < 3:
            return self._refused(f'only {len(detections)} detections')
        angle = self.rotation(detections)
        if isinstance(angle, str):
            return self._refused(angle)
        n = self.lattice.n_markers
        results = []

        def complete(result) -> bool:
            pairs = len(result[0])
            return n - pairs <= _COMPLETE and len(detections) - pairs <= _COMPLETE

        # With about as many detections as markers the centroids give the shift directly, even
        # under a press that spreads the votes (a flat stimulus pushes the lattice outwards).
        if abs(len(detections) - n) <= _COMPLETE:
            centroid = detections.mean(axis=0) - self._centroid
            results.append(self._fine(angle, centroid, detections))
        if not results or not complete(results[0]):
            placements = self.shifts(angle, detections)
            if isinstance(placements, str) and not results:
                return self._refused(placements)
            for shift in [] if isinstance(placements, str) else placements:
                if results and np.hypot(*(shift - results[0][3])) < 0.5 * self.lattice.spacing:
                    continue
                results.append(self._fine(angle, shift, detections))
                if complete(results[-1]):
                    break
        results.sort(key=lambda result: len(result[0]), reverse=True)
        if len(results) > 1 and len(results[1][0]) > len(results[0][0]) - self.min_margin:
            return self._refused(
                f'two placements of the lattice '
                f'{np.hypot(*(results[0][2] - results[1][2]).mean(axis=0)):.0f} px apart match '
                f'{len(results[0][0])} and {len(results[1][0])} markers'
            )
        rows, cols, predicted, _ = results[0]
        angle = rigid_fit(self.lattice.reference, predicted)[0]
        shift = predicted.mean(axis=0) - self._centroid
        matched = np.zeros(n, bool)
        matched[rows] = True
        estimate = predicted.copy()
        estimate[rows] = detections[cols]
        lost = np.flatnonzero(~matched)
        if len(lost) and len(rows):
            idx, guess = self.lattice.neighbour_prediction(estimate, predicted, matched, lost)
            estimate[idx] = guess
        return Correspondence(rows, given[cols], estimate, float(np.rad2deg(angle)), shift)

"""A reference marker set from tap frames alone, for folders with no no-contact frame.

Many public TacTip data sets hold only taps: every frame is pressed. The rest
position of each pin is then estimated from the taps themselves:

1. seed: the first sampled tap whose detections form the pin lattice
   (``MarkerTracker``'s reference check) gives a provisional reference and the
   markers' identities;
2. every sampled tap is matched to it (``correspondence.ReferenceMatcher``:
   single frames, the skin shifted or twisted), and each marker's reference
   becomes its **median position over the taps** that matched it (a press moves a
   pin in some taps and not in others; the median ignores the dents);
3. the medians are put in canonical order (``ordering.canonical_order``) and
   checked as a lattice (``ordering.lattice_defect``); steps 2-3 run again
   against this less deformed reference.

What it cannot give: the pins' true rest positions. Each marker keeps the
median of its tap displacements as an offset (the same for every tap), so
displacements from this reference are the true ones minus a fixed vector. A
model that standardises its inputs per element (the MDN does) does not see a
fixed offset, but train and test sets must share one reference: convert the
test folder with ``--reference TRAIN.h5`` (the training set's reference).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

from .correspondence import ReferenceMatcher
from .ordering import OrderingError, canonical_order, lattice_defect
from .tracking import Lattice, MarkerTracker

#: Taps sampled (evenly over the table) for the medians.
DEFAULT_SAMPLE = 500
#: A marker must be matched in at least this fraction of the sampled taps to get a median.
MIN_MATCHED_FRACTION = 0.5
#: Rounds of matching against the medians (the first round matches against the seed tap).
ROUNDS = 2


class TapReferenceError(ValueError):
    """The taps do not give a reference (no tap forms the lattice, markers rarely matched)."""


@dataclass
class TapReference:
    """The reference estimated from taps and how it was found."""

    #: (n, 2) px, canonical order.
    positions: np.ndarray
    #: The tap whose detections seeded the identities.
    seed: str
    #: Taps sampled, and how many of them matched at least ``min_matched`` markers.
    sampled: int
    used: int
    #: Median markers matched per used tap in the last round.
    median_matched: float
    #: Median over markers of the median distance (px) of a marker's tap positions from its
    #: reference position: how deformed a typical tap is from this reference.
    median_spread_px: float


def sample_indices(count: int, size: int = DEFAULT_SAMPLE) -> list[int]:
    """``size`` indices spread evenly over ``range(count)``, first and last included, sorted."""
    if count <= size:
        return list(range(count))
    return sorted(set(np.linspace(0, count - 1, size).round().astype(int).tolist()))


def _ordered(positions: np.ndarray, n_markers: int, start_angle_deg: float) -> np.ndarray | str:
    """``positions`` in canonical order, or why they form no lattice."""
    try:
        order = canonical_order(positions, n_markers, start_angle_deg)
    except OrderingError as error:
        return str(error)
    ordered = positions[order]
    return lattice_defect(ordered) or ordered


def reference_from_taps(
    taps: list[tuple[str, np.ndarray]],
    n_markers: int,
    start_angle_deg: float = 0.0,
    min_matched: int | None = None,
    progress: bool = False,
) -> TapReference:
    """The reference from ``taps``: (name, detections (M, 2) px) in a fixed order.

    ``min_matched`` (default 80 % of the markers) is the least a tap must match to count;
    ``progress`` shows a progress bar per round. The result depends only on the taps and
    their order (no randomness).
    """
    if min_matched is None:
        min_matched = int(np.ceil(0.8 * n_markers))
    seed = None
    for name, detections in taps:
        if len(detections) < n_markers:
            continue
        tracker = MarkerTracker(n_markers, reference_frames=1, start_angle_deg=start_angle_deg)
        if tracker.update(detections).state != 'waiting':
            seed, reference = name, tracker.reference
            break
    if seed is None:
        raise TapReferenceError(
            f'none of the {len(taps)} sampled taps shows the {n_markers}-marker lattice '
            '(every pin a blob of its own, none merged); give a no-contact frame with '
            '--reference, or --detector with a configuration that finds every pin'
        )
    for round_ in range(ROUNDS):
        matcher = ReferenceMatcher(Lattice(reference))
        stack = []
        desc = f'reference: match taps ({round_ + 1} of {ROUNDS})'
        for _, detections in tqdm(taps, desc=desc, unit='tap', disable=not progress):
            found = matcher.match(detections)
            if len(found.rows) >= min_matched:
                stack.append(found.positions(detections))
        if not stack:
            raise TapReferenceError(
                f'no sampled tap matched {min_matched} of the {n_markers} markers of the seed '
                f'tap {seed}'
            )
        stack = np.array(stack)
        seen = np.isfinite(stack[..., 0]).sum(axis=0)
        rare = np.flatnonzero(seen < MIN_MATCHED_FRACTION * len(stack))
        if len(rare):
            raise TapReferenceError(
                f'{len(rare)} markers were matched in fewer than '
                f'{MIN_MATCHED_FRACTION:.0%} of the {len(stack)} usable taps (e.g. marker '
                f'{rare[0]}: {seen[rare[0]]}); the taps do not show every pin often enough'
            )
        median = np.nanmedian(stack, axis=0)
        ordered = _ordered(median, n_markers, start_angle_deg)
        if isinstance(ordered, str):
            raise TapReferenceError(
                f'the markers\' median positions over {len(stack)} taps form no lattice '
                f'({ordered})'
            )
        reference = ordered
    spread = np.nanmedian(np.hypot(*(stack - median).transpose(2, 0, 1)), axis=0)
    return TapReference(
        positions=reference,
        seed=seed,
        sampled=len(taps),
        used=len(stack),
        median_matched=float(np.median(np.isfinite(stack[..., 0]).sum(axis=1))),
        median_spread_px=float(np.median(spread)),
    )

"""A detector configuration found from one no-contact reference frame (``detect --suggest``).

Real frames differ from the simulator's: 640x480 colour or grey from a USB
camera, or small frames (256x256) already cropped and thresholded to black and
white, with glare and the housing rim at the border. From the frame and the
expected marker count this finds:

1. scale: the lattice of n pins (rings 0..K) spans about 2K spacings of the
   shorter side; the local-mean window, blur and downscale follow from that
   spacing (binary frames get no blur, small markers no downscale);
2. polarity (``invert``) and threshold, from the frame: every threshold is tried
   on both sides (bright pins on dark gel, dark pins on a bright membrane) and
   kept when the n pins it gives form the hexagonal lattice
   (``ordering.lattice_defect``); the side with more such thresholds wins
   (neither is assumed), and of its thresholds that give exactly n pins inside
   the mask, the middle one;
3. area limits from the pins' median area, never narrower than the pins found (a small or
   clipped rim pin stays in);
4. the circular mask: centred on the pins, just beyond the outermost ring and
   short of the nearest extra blob (glare, the housing rim), and the ROI as the
   mask's bounding box.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .detection import DetectorConfig, MarkerDetector
from .ordering import (
    OrderingError,
    canonical_order,
    lattice_defect,
    nearest_neighbour_distances,
    rings_for,
)

_GREY_THRESHOLDS = (4.0, 6.0, 8.0, 12.0, 16.0, 24.0, 32.0, 48.0, 64.0)
_BINARY_THRESHOLDS = (32.0, 64.0, 96.0, 128.0)


class SuggestError(ValueError):
    """No configuration gives the expected marker lattice in this frame."""


@dataclass
class Suggestion:
    config: DetectorConfig
    #: The markers the configuration finds in the frame.
    found: int
    #: Blobs the permissive detector found before the mask.
    unmasked: int
    #: (n, 2) the reference markers in canonical order.
    markers: np.ndarray
    #: True when the frame held only 0 and 255 (thresholded by the collection pipeline).
    binary: bool = False
    #: Which side of the threshold the pins are on, and the evidence (both sides are swept).
    polarity: str = ''


def _odd(value: float, low: int = 3) -> int:
    return max(low, int(round(value)) | 1)


def _lattice(points: np.ndarray, n_markers: int, start_angle_deg: float):
    """The n pins of ``points`` in canonical order, or the reason they form no lattice."""
    try:
        chosen = points[canonical_order(points, n_markers, start_angle_deg)]
    except OrderingError as error:
        return str(error)
    return lattice_defect(chosen) or chosen


def suggest_config(image: np.ndarray, n_markers: int, start_angle_deg: float = 0.0) -> Suggestion:
    """Find a detector configuration that gives ``n_markers`` pins in ``image``.

    Polarity is decided by the frame: both sides of the threshold are swept, and the
    side on which the pins form the lattice at more thresholds wins (bright pins on
    dark gel, or dark pins on a bright membrane); neither is assumed.
    """
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if image.dtype != np.uint8 or image.ndim != 2:
        raise SuggestError(f'expected an 8-bit grey or colour image, got {image.dtype}')
    if n_markers < 7:
        raise SuggestError(f'--markers must be >= 7 to recognise a lattice, got {n_markers}')
    height, width = image.shape
    binary = bool(np.isin(np.unique(image), (0, 255)).all())
    spacing = 0.85 * min(height, width) / max(2 * rings_for(n_markers), 1)
    diameter = 0.45 * spacing
    base = DetectorConfig(
        blur_sigma=0.0 if binary else min(1.0, diameter / 6.0),
        block_size=_odd(2.2 * diameter, 5),
        min_area=max(2, int(0.05 * diameter**2)),
        max_area=max(10, int(4.0 * diameter**2)),
        downscale=2 if diameter >= 12.0 and not binary else 1,
    )
    thresholds = _BINARY_THRESHOLDS if binary else _GREY_THRESHOLDS
    sides = {}
    for invert in (False, True):
        candidates, counts, reasons = [], [], []
        for threshold in thresholds:
            config = base.updated(invert=invert, threshold=threshold)
            points, areas = MarkerDetector(config).detect_with_areas(image)
            counts.append(len(points))
            if len(points) < n_markers:
                continue
            chosen = _lattice(points, n_markers, start_angle_deg)
            if isinstance(chosen, str):
                reasons.append(f'threshold {threshold:g}: {chosen}')
                continue
            candidate = _masked(image, config, points, areas, chosen, n_markers, start_angle_deg)
            if candidate is not None:
                candidates.append(candidate)
        sides[invert] = (candidates, counts, reasons)
    invert = max(sides, key=lambda side: (len(sides[side][0]), side is False))
    candidates = sides[invert][0]
    if not candidates:
        raise SuggestError(
            f'no threshold gives a {n_markers}-marker lattice in this frame ('
            + '; '.join(_side_summary(sides, side, thresholds) for side in sides)
            + '); is it a no-contact reference frame with every marker in view as a blob of its '
            'own (not merged with glare or the housing rim)?'
        )
    exact = [c for c in candidates if c.found == n_markers]
    pool = exact or sorted(candidates, key=lambda c: abs(c.found - n_markers))[:1]
    chosen = pool[len(pool) // 2]
    chosen.binary = binary
    chosen.polarity = (
        f'{"dark" if invert else "bright"} pins: the lattice at {len(candidates)} of '
        f'{len(thresholds)} thresholds, {len(sides[not invert][0])} with '
        f'{"bright" if invert else "dark"} pins'
    )
    return chosen


def _side_summary(sides, invert, thresholds) -> str:
    """One polarity's sweep in words, for the refusal."""
    _, counts, reasons = sides[invert]
    name = 'dark pins (invert)' if invert else 'bright pins'
    text = f'{name}: {min(counts)}-{max(counts)} blobs at thresholds {thresholds[0]:g}-'
    text += f'{thresholds[-1]:g}'
    return f'{text}, {reasons[len(reasons) // 2]}' if reasons else text


def _masked(image, config, points, areas, chosen, n_markers, start_angle_deg):
    """A Suggestion with area limits, mask and ROI around the ``chosen`` pins, or None."""
    height, width = image.shape
    order = {tuple(p): i for i, p in enumerate(points)}
    index = np.array([order[tuple(p)] for p in chosen])
    area = float(np.median(areas[index]))
    centre = chosen.mean(axis=0)
    radius_of = np.hypot(*(points - centre).T)
    outer = float(radius_of[index].max())
    rim = radius_of[index] > 0.8 * outer
    rim_spacing = float(np.median(nearest_neighbour_distances(chosen)[rim]))
    extra = np.setdiff1d(np.arange(len(points)), index)
    beyond = radius_of[extra][radius_of[extra] > outer]
    radius = outer + 0.6 * rim_spacing
    if len(beyond):
        radius = min(radius, 0.5 * (outer + float(beyond.min())))
    pad = config.block_size
    x0 = int(max(0, np.floor(centre[0] - radius - pad)))
    y0 = int(max(0, np.floor(centre[1] - radius - pad)))
    x1 = int(min(width, np.ceil(centre[0] + radius + pad)))
    y1 = int(min(height, np.ceil(centre[1] + radius + pad)))
    crop = (x0, y0, x1 - x0, y1 - y0)
    fraction = radius / (min(crop[2], crop[3]) / 2.0)
    if fraction > 2.0:
        return None
    config = config.updated(
        # Wide of the median area, and never narrower than the pins the lattice was found with
        # (a small or clipped rim pin must not fall out).
        min_area=max(1, min(int(0.15 * area), int(0.8 * areas[index].min()))),
        max_area=max(2, int(np.ceil(4.0 * area)), int(np.ceil(1.25 * areas[index].max()))),
        crop=None if crop == (0, 0, width, height) else crop,
        mask_center=(round(float(centre[0] - x0), 2), round(float(centre[1] - y0), 2)),
        mask_radius=round(float(fraction), 4),
    )
    found = MarkerDetector(config).detect(image)
    if len(found) < n_markers:
        return None
    markers = _lattice(found, n_markers, start_angle_deg)
    if isinstance(markers, str):
        return None
    return Suggestion(config, len(found), len(points), markers)

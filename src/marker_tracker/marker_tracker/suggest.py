"""A detector configuration found from one frame of a TacTip (``detect --suggest``).

Real frames differ from the simulator's: 640x480 colour or grey from a USB camera, or small
frames (128x128, 256x256) already cropped and thresholded to black and white, with glare,
bright arcs of the housing and blobs outside it near the border; domes squeeze their outer
rings on some sensors and spread them on others; a lab may not know its pin count, and may
have no no-contact frame (a tap frame, pins displaced by the contact, works too). From the
frame alone (the pin count optional) this finds:

1. scale, measured, not assumed: for each polarity the permissive detector runs with a
   local-mean window of a tenth of the frame, then with one set from the pin spacing and pin
   size that found (median nearest-neighbour distance; the largest pins' diameter), so the
   window, blur, downscale and area limits scale with the pins at any frame size;
2. polarity (``invert``) and threshold: every threshold is tried on both sides (bright pins on
   dark gel, dark pins on a bright membrane); before the lattice is grown, blobs unlike a pin
   of the lattice are dropped (isolated blobs near the border, housing fragments of another
   size than their neighbours); a threshold counts when its pins form the hexagonal lattice
   (``ordering.lattice_defect``); the side with more such thresholds wins (neither is
   assumed);
3. the pin count, when not given: the largest full hexagonal lattice (1 + 3k(k+1) pins,
   ``ordering.lattice_count``) at each threshold, the count most thresholds agree on;
4. area limits from the pins' areas (wide of the median, never narrower than the pins found),
   the circular mask just beyond the outermost ring and short of the nearest extra blob, the
   ROI as the mask's bounding box; of the thresholds giving exactly n pins, the middle one.

``suggest_detector`` is the entry point (``images_to_dataset`` and ``detect --suggest`` call
it); ``Suggestion.lines`` says in words what was found and decided.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.spatial import cKDTree

from .detection import DetectorConfig, MarkerDetector
from .ordering import (
    HEX_COUNTS,
    OrderingError,
    canonical_order,
    lattice_count,
    lattice_defect,
    nearest_neighbour_distances,
    rings_for,
)

_GREY_THRESHOLDS = (4.0, 6.0, 8.0, 12.0, 16.0, 24.0, 32.0, 48.0, 64.0)
_BINARY_THRESHOLDS = (32.0, 64.0, 96.0, 128.0)

#: A blob is dropped before the lattice is grown when its nearest neighbour is further than
#: this many times the median nearest-neighbour distance of its six nearest blobs (a blob
#: outside the housing near the border), or its area differs from theirs by more than this
#: factor squared (a fragment of a housing arc among pins; pins change size smoothly).
_ALIEN = 2.2


#: More pin-like blobs than this many times the pins of the largest lattice sought: noise,
#: not worth growing a lattice on.
_CROWD = 3


class SuggestError(ValueError):
    """No configuration gives a pin lattice in this frame."""


@dataclass
class Suggestion:
    """What ``suggest_detector`` found in a frame and the detector it decided on."""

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
    #: The pin count: the one given, or the one found (``count_found``).
    n_markers: int = 0
    #: True when the pin count was found from the frame, not given.
    count_found: bool = False
    #: Median distance (px) from a pin to its nearest neighbour, over the pins.
    spacing_px: float = 0.0
    #: What was found and decided, in words, one line each (``detect --suggest`` prints them).
    lines: list[str] = field(default_factory=list)


def _odd(value: float, low: int = 3) -> int:
    return max(low, int(round(value)) | 1)


def _lattice(points: np.ndarray, n_markers: int, start_angle_deg: float):
    """The n pins of ``points`` in canonical order, or the reason they form no lattice."""
    try:
        chosen = points[canonical_order(points, n_markers, start_angle_deg)]
    except OrderingError as error:
        return str(error)
    return lattice_defect(chosen) or chosen


def pin_like(points: np.ndarray, areas: np.ndarray) -> np.ndarray:
    """Which blobs could be pins of a lattice: not isolated from their neighbours (a blob
    outside the housing), not of another size than them (a housing fragment); see
    ``_ALIEN``. Scale-free: only ratios to the blob's own neighbourhood count."""
    if len(points) < 8:
        return np.ones(len(points), bool)
    distances, index = cKDTree(points).query(points, k=7)
    nn = distances[:, 1]
    local_nn = np.median(nn[index[:, 1:]], axis=1)
    local_area = np.median(areas[index[:, 1:]], axis=1)
    ratio = areas / np.maximum(local_area, 1e-9)
    return (nn <= _ALIEN * local_nn) & (ratio <= _ALIEN**2) & (ratio >= _ALIEN**-2)


def _measured_base(image: np.ndarray, binary: bool, invert: bool):
    """(base configuration, pin spacing px, pin diameter px) measured on one side of the
    threshold: a permissive pass with a window of a tenth of the frame, then one with the
    window from the spacing and pin size that found; None when too few blobs."""
    block = _odd(0.1 * min(image.shape), 5)
    found = None
    for _ in range(2):
        config = DetectorConfig(
            blur_sigma=0.0 if binary else 0.7,
            block_size=block,
            threshold=64.0 if binary else 8.0,
            min_area=2,
            max_area=max(10, block * block // 2),
            downscale=1,
            invert=invert,
        )
        points, areas = MarkerDetector(config).detect_with_areas(image)
        if len(points) < HEX_COUNTS[0]:
            break
        keep = pin_like(points, areas)
        points, areas = points[keep], areas[keep]
        spacing = float(np.median(nearest_neighbour_distances(points)))
        diameter, largest = 2.0 * np.sqrt(np.percentile(areas, [50, 90]) / np.pi)
        found = (spacing, float(diameter), float(np.percentile(areas, 5)), float(areas.max()))
        block = _odd(max(spacing, 1.5 * largest), 5)  # 1.5 diameters of the largest pins
    if found is None:
        return None
    spacing, diameter, smallest, largest = found
    base = DetectorConfig(
        blur_sigma=0.0 if binary else round(min(1.0, diameter / 6.0), 2),
        block_size=block,
        min_area=max(2, int(0.1 * smallest)),  # foreshortened rim pins are small
        max_area=max(10, int(4.0 * largest)),
        downscale=2 if diameter >= 12.0 and not binary else 1,
        invert=invert,
    )
    return base, spacing, diameter


def suggest_detector(
    frame: np.ndarray, markers: int | None = None, start_angle_deg: float = 0.0
) -> Suggestion:
    """Find a detector configuration, the pin count, polarity and pin spacing from one frame.

    ``frame``: an 8-bit grey, colour (BGR) or 0/255 thresholded image of the sensor, a
    no-contact frame or a tap frame (pins displaced by the contact). ``markers``: the pin
    count, or None (or 'auto') to find it (the largest full hexagonal lattice, 1 + 3k(k+1)).
    Polarity, scale, threshold, areas and mask come from the frame; the returned
    ``Suggestion`` holds the configuration (``config``), the count (``n_markers``,
    ``count_found``), the polarity (``config.invert``, ``polarity`` in words), the pins'
    median nearest-neighbour spacing (``spacing_px``), the reference pins in canonical order
    (``markers``) and ``lines``: what was found and decided. Raises ``SuggestError`` (with
    what each polarity gave) when no threshold gives a pin lattice.
    """
    image = frame
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if image.dtype != np.uint8 or image.ndim != 2:
        raise SuggestError(f'expected an 8-bit grey or colour image, got {image.dtype}')
    if markers == 'auto':
        markers = None
    if markers is not None and markers < 7:
        raise SuggestError(f'--markers must be >= 7 to recognise a lattice, got {markers}')
    binary = bool(np.isin(np.unique(image), (0, 255)).all())
    thresholds = _BINARY_THRESHOLDS if binary else _GREY_THRESHOLDS
    sides = {}
    for invert in (False, True):
        sides[invert] = _sweep(image, binary, invert, thresholds, markers, start_angle_deg)
    invert = max(sides, key=lambda side: (len(sides[side]['candidates']), side is False))
    side = sides[invert]
    candidates = side['candidates']
    if not candidates:
        what = f'{markers}-marker' if markers else 'pin'
        raise SuggestError(
            f'no threshold gives a {what} lattice in this frame ('
            + '; '.join(_side_summary(sides[s], s, thresholds) for s in sides)
            + '); is it a frame with every marker in view as a blob of its own (not '
            'merged with glare or the housing rim)?'
        )
    votes = Counter(c.n_markers for c in candidates)
    # The largest accepted lattice: a threshold that loses a faint or clipped rim pin gives a
    # lattice one ring short, and no blobs beyond the rim can fake a further full ring that
    # the lattice check accepts.
    count = markers or max(votes)
    pool = [c for c in candidates if c.n_markers == count]
    exact = [c for c in pool if c.found == count]
    pool = exact or sorted(pool, key=lambda c: abs(c.found - count))[:1]
    chosen = pool[len(pool) // 2]
    other = len(sides[not invert]['candidates'])
    chosen.binary = binary
    chosen.count_found = markers is None
    chosen.polarity = (
        f'{"dark" if invert else "bright"} pins: the lattice at {len(candidates)} of '
        f'{side["tried"]} thresholds and windows, {other} with '
        f'{"bright" if invert else "dark"} pins'
    )
    chosen.lines = _report(image, binary, chosen, side, votes, markers, thresholds)
    return chosen


def suggest_config(image: np.ndarray, n_markers: int, start_angle_deg: float = 0.0) -> Suggestion:
    """``suggest_detector`` with the pin count given (the call sites before counts were
    found)."""
    return suggest_detector(image, n_markers, start_angle_deg)


def _sweep(image, binary, invert, thresholds, markers, start_angle_deg) -> dict:
    """One polarity's threshold sweep: its candidates, blob counts and refusal reasons."""
    result = {'candidates': [], 'counts': [], 'reasons': [], 'dropped': 0, 'rings': {}, 'tried': 0}
    measured = _measured_base(image, binary, invert)
    if measured is None:
        result['reasons'].append(f'fewer than {HEX_COUNTS[0]} blobs at any scale')
        return result
    base, result['spacing'], result['diameter'] = measured
    # Two windows: the measured one, and a narrower one that keeps faint, foreshortened rim
    # pins of a squeezed dome above their local mean.
    windows = sorted({base.block_size, _odd(0.7 * base.block_size, 5)}, reverse=True)
    for block, threshold in ((b, t) for b in windows for t in thresholds):
        result['tried'] += 1
        config = base.updated(threshold=threshold, block_size=block)
        points, areas = MarkerDetector(config).detect_with_areas(image)
        result['counts'].append(len(points))
        keep = pin_like(points, areas)
        result['dropped'] = max(result['dropped'], int((~keep).sum()))
        pins, pin_areas = points[keep], areas[keep]
        if len(pins) > _CROWD * (markers or HEX_COUNTS[-1]):
            result['reasons'].append(f'threshold {threshold:g}: {len(pins)} blobs, no lattice')
            continue
        n = markers
        if n is None:
            n, text = lattice_count(pins, start_angle_deg)
            result['rings'][block, threshold] = text
            if not n:
                result['reasons'].append(f'threshold {threshold:g}: {text}')
                continue
        if len(pins) < n:
            result['reasons'].append(f'threshold {threshold:g}: {len(pins)} pin-like blobs')
            continue
        chosen = _lattice(pins, n, start_angle_deg)
        if isinstance(chosen, str):
            result['reasons'].append(f'threshold {threshold:g}: {chosen}')
            continue
        candidate = _masked(image, config, pins, pin_areas, chosen, n, start_angle_deg)
        if candidate is None:
            result['reasons'].append(f'threshold {threshold:g}: the mask loses pins')
            continue
        candidate.unmasked = len(points)
        result['candidates'].append(candidate)
    return result


def _side_summary(side, invert, thresholds) -> str:
    """One polarity's sweep in words, for the refusal."""
    counts, reasons = side['counts'], side['reasons']
    name = 'dark pins (invert)' if invert else 'bright pins'
    if not counts:
        return f'{name}: {reasons[0]}'
    text = f'{name}: {min(counts)}-{max(counts)} blobs at thresholds {thresholds[0]:g}-'
    text += f'{thresholds[-1]:g}'
    return f'{text}, {reasons[len(reasons) // 2]}' if reasons else text


def _report(image, binary, chosen, side, votes, markers, thresholds) -> list[str]:
    """What ``suggest_detector`` found and decided, one line each."""
    height, width = image.shape
    pins = chosen.markers
    radius = np.hypot(*(pins - pins[0]).T)
    nn = nearest_neighbour_distances(pins)
    outer = radius > 0.8 * radius.max()
    inner = radius <= 0.3 * radius.max()
    centre_nn, rim_nn = float(np.median(nn[inner])), float(np.median(nn[outer]))
    ratio = rim_nn / centre_nn
    way = 'spreading' if ratio > 1.05 else 'squeezing' if ratio < 0.95 else 'even'
    cfg = chosen.config
    kind = 'binary (0/255)' if binary else 'grey'
    rings = rings_for(chosen.n_markers)
    if markers is None:
        agreed = ', '.join(f'{n}: {votes[n]}' for n in sorted(votes))
        count = (
            f'count: {chosen.n_markers} pins found (rings 0-{rings}; counts per threshold '
            f'{agreed}; at the chosen one {side["rings"][cfg.block_size, cfg.threshold]})'
        )
    else:
        count = f'count: {chosen.n_markers} pins given (rings 0-{rings})'
    lines = [
        f'frame: {width}x{height} {kind}',
        count,
        f'polarity: {chosen.polarity}',
        f'scale: pin spacing {chosen.spacing_px:.1f} px (centre {centre_nn:.1f}, rim '
        f'{rim_nn:.1f}: {way} {ratio:.2f}x towards the rim); window {cfg.block_size} px from '
        f'the measured spacing {side["spacing"]:.1f} px and pin diameter '
        f'{side["diameter"]:.1f} px',
        f'decided: threshold {cfg.threshold:g}, areas {cfg.min_area}-{cfg.max_area} px2, blur '
        f'{cfg.blur_sigma:g} px, downscale {cfg.downscale}, mask radius {cfg.mask_radius:g} of '
        f'the ROI {cfg.crop}',
        f'found: {chosen.found} markers with it, {chosen.unmasked} blobs before the mask, '
        f'up to {side["dropped"]} not pin-like blobs dropped before the lattice was grown',
    ]
    return lines


def _masked(image, config, points, areas, chosen, n_markers, start_angle_deg):
    """A Suggestion with area limits, mask and ROI around the ``chosen`` pins, or None."""
    height, width = image.shape
    order = {tuple(p): i for i, p in enumerate(points)}
    index = np.array([order[tuple(p)] for p in chosen])
    area = float(np.median(areas[index]))
    centre = chosen.mean(axis=0)
    outer = float(np.hypot(*(chosen - centre).T).max())
    rim = np.hypot(*(chosen - centre).T) > 0.8 * outer
    rim_spacing = float(np.median(nearest_neighbour_distances(chosen)[rim]))
    config = config.updated(
        # Wide of the median area, and never narrower than the pins the lattice was found with
        # (a small or clipped rim pin must not fall out, nor a large one where pins grow).
        min_area=max(1, min(int(0.15 * area), int(0.8 * areas[index].min()))),
        max_area=max(2, int(np.ceil(4.0 * area)), int(np.ceil(1.25 * areas[index].max()))),
    )
    radius = outer + 0.6 * rim_spacing
    others = np.delete(points, index, axis=0)
    for _ in range(2):  # the wider area limits may admit a speck beyond the rim: mask it too
        beyond = np.hypot(*(others - centre).T)
        beyond = beyond[beyond > outer + 1e-6]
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
            crop=None if crop == (0, 0, width, height) else crop,
            mask_center=(round(float(centre[0] - x0), 2), round(float(centre[1] - y0), 2)),
            mask_radius=round(float(fraction), 4),
        )
        found = MarkerDetector(config).detect(image)
        if len(found) <= n_markers:
            break
        others = found[cKDTree(chosen).query(found)[0] > 0.3 * rim_spacing]  # not the pins
    if len(found) < n_markers:
        return None
    markers = _lattice(found, n_markers, start_angle_deg)
    if isinstance(markers, str):
        return None
    spacing = float(np.median(nearest_neighbour_distances(markers)))
    return Suggestion(
        config, len(found), len(points), markers, n_markers=n_markers, spacing_px=spacing
    )

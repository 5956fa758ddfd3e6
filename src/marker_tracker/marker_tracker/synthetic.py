"""Synthetic TacTip frames with known marker centres, for tests and benchmarks.

``hex_lattice`` lays out pins in the canonical order of ``ordering`` (centre,
then hexagonal rings walked counter-clockwise on screen from the +x corner), built by
walking the rings, independently of the sorting code it is used to test.
``render`` draws anti-aliased discs (exact sub-pixel centres) with blur, noise
and gain. ``realistic_frame`` imitates a real TacTip image: bright pins on dark
gel, LED-ring lighting that brightens towards the rim and is uneven across the
tip, a glare crescent at the rim, a dark housing outside the tip, and pins
smaller and dimmer near the edge where the dome foreshortens them.
``colour_rig_frame`` and ``binary_frame`` imitate the two kinds of lab data
sets: 640x480 colour camera frames with glare and bright spots on the housing
rim, and small frames already thresholded to 0/255 by a collection pipeline.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial import cKDTree

from .ordering import rings_for


def hex_lattice(n_markers: int, spacing: float = 1.0) -> np.ndarray:
    """(n, 2) pin offsets from the centre pin, canonical order, image axes (y down)."""
    directions = np.array([[np.cos(a), -np.sin(a)] for a in np.deg2rad(np.arange(0, 360, 60))])
    points = [np.zeros(2)]
    ring = 0
    while len(points) < n_markers:
        ring += 1
        for side in range(6):
            start, end = ring * directions[side], ring * directions[(side + 1) % 6]
            for j in range(ring):
                points.append(start + (end - start) * j / ring)
    return np.array(points[:n_markers]) * spacing


def dome_positions(
    n_markers: int,
    centre=(320.0, 240.0),
    spacing: float = 28.0,
    dome_radius: float = 200.0,
    rotation_deg: float = 0.0,
    jitter: np.ndarray | None = None,
) -> np.ndarray:
    """Pins on a hemispherical tip seen from inside: the flat lattice wrapped on the dome.

    ``jitter`` ((n, 2) px, optional) moves the pins on the dome's surface before the
    wrapping (moulding tolerance), so the image compresses it with the lattice."""
    flat = hex_lattice(n_markers, spacing)
    c, s = np.cos(np.deg2rad(rotation_deg)), np.sin(np.deg2rad(rotation_deg))
    flat = flat @ np.array([[c, s], [-s, c]])
    if jitter is not None:
        flat = flat + jitter
    r = np.hypot(*flat.T)
    scale = np.where(
        r > 0,
        dome_radius * np.sin(np.minimum(r / dome_radius, np.pi / 2)) / np.maximum(r, 1e-12),
        1.0,
    )
    return np.asarray(centre) + flat * scale[:, None]


def render(
    positions: np.ndarray,
    shape=(480, 640),
    radius=4.0,
    amplitude=180.0,
    background=30.0,
    blur_sigma: float = 0.8,
    noise_sigma: float = 2.0,
    gain: float = 1.0,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """A mono8 frame of bright discs centred exactly at ``positions`` ((n, 2) px, x, y).

    ``radius`` and ``amplitude`` are scalars or per-pin arrays; ``background`` a
    scalar or an image; ``gain`` scales the whole frame (brightness drift).
    """
    positions = np.asarray(positions, dtype=np.float64)
    n = len(positions)
    radius = np.broadcast_to(np.asarray(radius, dtype=np.float64), (n,))
    amplitude = np.broadcast_to(np.asarray(amplitude, dtype=np.float64), (n,))
    canvas = np.zeros(shape, np.float32)
    canvas += np.asarray(background, dtype=np.float32)
    half = int(np.ceil(radius.max() + 2)) if n else 0
    offsets = np.arange(-half, half + 1)
    height, width = shape
    for (x, y), r, a in zip(positions, radius, amplitude, strict=True):
        ix, iy = int(np.floor(x)), int(np.floor(y))
        xs, ys = ix + offsets, iy + offsets
        xin, yin = (xs >= 0) & (xs < width), (ys >= 0) & (ys < height)
        if not xin.any() or not yin.any():
            continue
        d = np.hypot(xs[None, xin] - x, ys[yin, None] - y)
        canvas[ys[yin][0] : ys[yin][-1] + 1, xs[xin][0] : xs[xin][-1] + 1] += a * np.clip(
            r + 0.5 - d, 0.0, 1.0
        )
    if blur_sigma > 0:
        canvas = cv2.GaussianBlur(canvas, (0, 0), blur_sigma)
    canvas *= gain
    if noise_sigma > 0:
        rng = rng if rng is not None else np.random.default_rng()
        canvas += rng.normal(0.0, noise_sigma, canvas.shape).astype(np.float32)
    return np.clip(canvas + 0.5, 0, 255).astype(np.uint8)


def realistic_frame(
    n_markers: int = 127,
    shape=(480, 640),
    rng: np.random.Generator | None = None,
    positions: np.ndarray | None = None,
    tip_radius: float = 200.0,
    glare: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """A frame like a real TacTip's; returns (image, true pin centres (n, 2))."""
    rng = rng if rng is not None else np.random.default_rng(0)
    height, width = shape
    centre = np.array([width / 2.0 - 6.0, height / 2.0 + 4.0])
    if positions is None:
        positions = dome_positions(
            n_markers, centre, spacing=33.0, dome_radius=205.0, rotation_deg=3.0
        )
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    r = np.hypot(xx - centre[0], yy - centre[1]) / tip_radius
    gel = 18.0 + 45.0 * np.clip(r, 0, 1) ** 4 + 14.0 * (xx - centre[0]) / tip_radius
    background = np.where(r < 1.0, gel, 6.0).astype(np.float32)
    if glare:
        angle = np.degrees(np.arctan2(yy - centre[1], xx - centre[0]))
        band = np.exp(-(((r - 0.97) * tip_radius / 5.0) ** 2)) * (np.abs(angle + 40.0) < 35.0)
        background += (200.0 * band).astype(np.float32)
        background = cv2.GaussianBlur(background, (0, 0), 2.0)
    rho = np.hypot(*(positions - centre).T) / tip_radius
    radius = 5.0 - 2.2 * rho**2
    amplitude = 170.0 - 100.0 * rho**2
    image = render(
        positions, shape, radius, amplitude, background, blur_sigma=1.2, noise_sigma=3.0, rng=rng
    )
    return image, positions


def rim_spots(centre, radius: float, count: int, phase: float = 0.3) -> np.ndarray:
    """(count, 2) points evenly round a circle: bright spots on the housing rim."""
    angles = phase + 2 * np.pi * np.arange(count) / max(count, 1)
    return np.asarray(centre) + radius * np.column_stack([np.cos(angles), np.sin(angles)])


def colour_rig_frame(
    n_markers: int = 127, rim_blobs: int = 3, rng: np.random.Generator | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """A 640x480 BGR frame like a USB camera's: the realistic frame (glare crescent), tinted,
    with ``rim_blobs`` marker-like bright spots on the housing rim; (image, true pins)."""
    rng = rng if rng is not None else np.random.default_rng(0)
    grey, truth = realistic_frame(n_markers, rng=rng)
    centre = np.array([314.0, 244.0])  # realistic_frame's tip centre
    spots = rim_spots(centre, 190.0, rim_blobs)
    grey = render(
        spots, grey.shape, 4.0, 160.0, grey.astype(np.float32), blur_sigma=0.0, noise_sigma=0.0
    )
    gains = np.array([0.85, 1.0, 0.7], np.float32)  # B, G, R: a greenish LED tint
    return np.clip(grey[..., None] * gains, 0, 255).astype(np.uint8), truth


def binary_frame(
    n_markers: int = 331,
    size: int = 256,
    rim_blobs: int = 8,
    rng: np.random.Generator | None = None,
    positions: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """A size x size frame thresholded to 0/255, white pins on black, white housing in the
    corners and ``rim_blobs`` white spots on the rim; (image, true pins)."""
    rng = rng if rng is not None else np.random.default_rng(0)
    rings = rings_for(n_markers)
    centre = np.array([size / 2.0, size / 2.0])
    outer = 0.38 * size  # outermost ring's radius (px)
    dome = 1.6 * outer
    spacing = dome * np.arcsin(outer / dome) / rings  # the flat spacing that wraps to ``outer``
    if positions is None:
        positions = dome_positions(n_markers, centre, spacing, dome_radius=dome)
    radius = 0.25 * spacing
    spots = rim_spots(centre, outer + 1.1 * spacing, rim_blobs)
    grey = render(
        np.vstack([positions, spots]),
        (size, size),
        radius,
        180.0,
        30.0,
        blur_sigma=0.8,
        noise_sigma=2.0,
        rng=rng,
    )
    yy, xx = np.mgrid[0:size, 0:size]
    housing = np.hypot(xx - centre[0], yy - centre[1]) > 0.49 * size
    image = np.where((grey > 105) | housing, 255, 0).astype(np.uint8)
    return image, positions


#: Variants of ``sensor_frame``: a camera frame in colour (BGR) or grey, or one thresholded
#: to 0/255 by a collection pipeline.
SENSOR_KINDS = ('colour', 'grey', 'binary')


def _outer_ring(n_markers: int) -> np.ndarray:
    """Indices of the outermost ring's pins in canonical order."""
    rings = rings_for(n_markers)
    return np.arange(1 + 3 * (rings - 1) * rings, n_markers)


#: The most squeezed outer ring (rad) ``sensor_frame`` draws for 331 pins in a camera frame
#: (False) and in a 256x256 thresholded one (True): beyond, the rim pins it draws merge or
#: fade into the gel and housing (a detection limit, not the lattice's); 127 pins go to 1.4.
_SQUEEZE_LIMIT = {False: 1.3, True: 1.2}


def sensor_frame(
    n_markers: int = 127,
    kind: str = 'binary',
    rng: np.random.Generator | None = None,
    dark_pins: bool = False,
    rim_pin: str | None = None,
    noise_rng: np.random.Generator | None = None,
    angle: float | None = None,
    *,
    spread: float | None = None,
    size: tuple[int, int] | None = None,
    pin_growth: float | None = None,
    arcs: int | None = None,
    border_blobs: bool = False,
    tap: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """A frame of a real TacTip as a lab records it, with seeded variation; (image, true pins).

    The lattice is wrapped on a dome seen from inside (its outer ring ``angle`` rad round
    the tip, default drawn from 0.7-1.4, so the rim's radial spacing is 0.17-0.75 of the
    centre's; for 331 pins 0.7-1.3 in a camera frame and 0.7-1.2 thresholded, whose rims
    cannot resolve the pins further), rotated, offset, slightly tilted (one axis 0.94-1 of the
    other), and its pins jittered on the dome by 3 % of a spacing; rim pins are smaller,
    and foreshortened where the dome squeezes them (a pin's radius at most 0.3 of the
    distance to its nearest neighbour). ``kind``: 'colour' (640x480 BGR, tinted, LED gradient,
    a glare crescent, spots on the housing rim, noise and blur), 'grey' (the same in grey) or
    'binary'
    (256x256 thresholded to 0/255: pins of 3-4 px, bright arcs of the housing rim near
    the border). ``dark_pins`` inverts the frame (dark pins on a bright membrane).
    ``rim_pin``: 'clipped' hides the outer 30-50 % of one rim pin behind the housing
    (still detected, its centre pulled inwards); 'merged' joins one rim pin to a
    housing arc (that pin is then no compact blob: one fewer pin is found). ``rng`` draws
    the sensor and the scene, ``noise_rng`` (default: seeded from ``rng``) the pixel noise,
    so frames of one sensor at rest differ by their noise only.

    Keywords (defaults keep the frames above): ``spread`` > 1 draws the other kind of dome,
    whose camera sees the pins spread towards the rim (the flat lattice's radius r mapped
    to r (1 + (spread - 1) u^2), u = r / the outer ring's: the rim's tangential spacing
    ``spread`` x the centre's, its radial 1 + 3 (spread - 1) x) instead of squeezed;
    ``size`` (height, width) the frame; ``pin_growth`` the pins' area at the outer ring over
    the centre's (pins sized from the spacing: 3.5 on the issue-22 sensor, < 1 shrinking);
    ``arcs`` the number of housing arcs (binary frames); ``border_blobs`` two compact blobs
    outside the housing near the border (one in a corner, a small one at the left edge);
    ``tap`` pins displaced by a contact, up to that many centre spacings (a tap frame).
    """
    if kind not in SENSOR_KINDS:
        raise ValueError(f'kind must be one of {SENSOR_KINDS}, got {kind!r}')
    rng = rng if rng is not None else np.random.default_rng(0)
    seed = int(rng.integers(2**32))
    noise_rng = noise_rng if noise_rng is not None else np.random.default_rng(seed)
    binary = kind == 'binary'
    height, width = size if size is not None else (256, 256) if binary else (480, 640)
    scale = min(height, width) / (256.0 if binary else 480.0)  # of the default frame
    outer_px = rng.uniform(0.36, 0.41) * min(height, width)  # outer ring radius in the image
    drawn = rng.uniform(0.7, _SQUEEZE_LIMIT[binary] if n_markers > 200 else 1.4)
    angle = drawn if angle is None else angle  # the outer ring's angle on the dome, rad
    rings = rings_for(n_markers)
    centre = np.array([width, height]) / 2.0 + rng.uniform(-0.04, 0.04, 2) * min(height, width)
    if spread is None:
        dome = outer_px / np.sin(angle)
        spacing = dome * angle / rings
        jitter = rng.normal(0.0, 0.03 * spacing, (n_markers, 2))
        truth = dome_positions(n_markers, centre, spacing, dome, rng.uniform(0.0, 60.0), jitter)
        rim_radial = spacing * np.cos(angle)
    else:
        spacing = outer_px / (rings * spread)
        flat = dome_positions(  # a dome of 1e9 px: the flat lattice, rotated and jittered
            n_markers,
            (0.0, 0.0),
            spacing,
            1e9,
            rng.uniform(0.0, 60.0),
            rng.normal(0.0, 0.03 * spacing, (n_markers, 2)),
        )
        u = np.hypot(*flat.T) / (rings * spacing)
        truth = centre + flat * (1.0 + (spread - 1.0) * u**2)[:, None]
        rim_radial = spacing * (1.0 + 3.0 * (spread - 1.0))
    tilt_axis = rng.uniform(0.0, np.pi)
    axis = np.array([np.cos(tilt_axis), np.sin(tilt_axis)])
    rel = truth - centre
    truth = centre + rel - (1.0 - rng.uniform(0.94, 1.0)) * (rel @ axis)[:, None] * axis
    rho = np.hypot(*(truth - centre).T) / outer_px  # 0 at the centre, 1 at the outer ring
    if pin_growth is None:
        pin = rng.uniform(1.6, 2.1) if binary else rng.uniform(0.16, 0.22) * spacing
        law = 1.0 - (0.2 if binary else 0.3) * rho**2
    else:  # sized from the spacing, any frame size; area pin_growth x at the outer ring
        pin = max(1.3, rng.uniform(0.17, 0.25) * spacing)
        law = np.sqrt(np.maximum(1.0 + (pin_growth - 1.0) * rho**2, 0.05))
    radius = pin * law * rng.uniform(0.92, 1.08, n_markers)
    nearest = cKDTree(truth).query(truth, k=2)[0][:, 1]
    if pin_growth is None:
        radius = np.minimum(radius, 0.3 * nearest)
    else:  # 1.2 px (thresholded) or 1.6 px (camera, blurred) at least, at any frame size;
        # clear of the nearest neighbour by half its distance
        radius = np.minimum(np.maximum(radius, 1.2 if binary else 1.6), 0.27 * nearest)
    if tap > 0.0:  # a contact pushes the pins out from where it presses
        press = centre + rng.uniform(-0.4, 0.4, 2) * outer_px
        width_px = rng.uniform(1.5, 3.0) * spacing
        away = truth - press
        push = np.exp(0.5 - (away**2).sum(axis=1) / (2.0 * width_px**2)) / width_px
        truth = truth + tap * spacing * push[:, None] * away
    # The housing holds the tip's edge a little beyond the outer ring (the radial spacing
    # there, but not closer than on a dome squeezed to 1.1 rad, where pins stay clear of it).
    # (Pins sized by ``pin_growth`` may be large at the rim: the edge 0.7 spacings out at least.)
    rim_gap = max(rim_radial, spacing * (np.cos(1.1) if pin_growth is None else 0.7))
    tip = outer_px + 0.9 * rim_gap  # the tip's edge, beyond the outer ring
    yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
    r = np.hypot(xx - centre[0], yy - centre[1]) / tip
    if binary:
        background = np.float32(30.0)
    else:
        lean = rng.uniform(-1.0, 1.0, 2)
        gel = (
            18.0
            + 45.0 * np.clip(r, 0, 1) ** 4
            + 14.0 * (lean[0] * (xx - centre[0]) + lean[1] * (yy - centre[1])) / tip
        )
        background = np.where(r < 1.0, gel, 6.0).astype(np.float32)
        direction = np.degrees(np.arctan2(yy - centre[1], xx - centre[0]))
        towards = rng.uniform(-180.0, 180.0)
        off = np.abs((direction - towards + 180.0) % 360.0 - 180.0)
        band = np.exp(-(((r - 1.0) * tip / 4.0) ** 2)) * (off < rng.uniform(20.0, 45.0))
        background = cv2.GaussianBlur(background + 200.0 * band.astype(np.float32), (0, 0), 2.0)
    fade = 0.0 if binary else 100.0 if pin_growth is None else 70.0  # dimmer at the rim
    amplitude = 180.0 - fade * rho**2
    grey = render(
        truth,
        (height, width),
        radius,
        amplitude,
        background,
        blur_sigma=rng.uniform(0.4, 0.7) if binary else rng.uniform(0.6, 1.3),
        noise_sigma=2.0 if binary else rng.uniform(1.0, 4.0),
        rng=noise_rng,
    )
    rim = _outer_ring(n_markers)
    if rim_pin == 'clipped':
        spot = truth[rng.choice(rim)]
        outward = (spot - centre) / np.hypot(*(spot - centre))
        depth = ((xx - spot[0]) * outward[0] + (yy - spot[1]) * outward[1]) / pin
        hidden = depth > 1.0 - 2.0 * rng.uniform(0.3, 0.5)
        near = np.hypot(xx - spot[0], yy - spot[1]) < 2.0 * pin
        grey[hidden & near] = np.uint8(30 if binary else 6)
    if binary:
        image = np.where(grey > 90, 255, 0).astype(np.uint8)
        arc_radius = outer_px + rng.uniform(1.0, 1.5) * rim_gap
        arc_radius = min(arc_radius, 0.49 * min(height, width))
        for start in rng.uniform(0.0, 360.0, rng.integers(2, 5) if arcs is None else arcs):
            cv2.ellipse(
                image,
                (int(round(centre[0])), int(round(centre[1]))),
                (int(round(arc_radius)),) * 2,
                0.0,
                start,
                start + rng.uniform(20.0, 120.0),
                255,
                max(1, int(round(rng.integers(2, 4) * scale))),
            )
        fragments = rim_spots(centre, arc_radius, int(rng.integers(0, 4)), rng.uniform(0, 6.3))
        for x, y in fragments:
            cv2.circle(image, (int(round(x)), int(round(y))), 2, 255, -1)
        if rim_pin == 'merged':
            pin = truth[rng.choice(rim)]
            outward = (pin - centre) / np.hypot(*(pin - centre))
            end = centre + outward * arc_radius
            at = np.degrees(np.arctan2(outward[1], outward[0]))
            cv2.ellipse(
                image,
                (int(round(centre[0])), int(round(centre[1]))),
                (int(round(arc_radius)),) * 2,
                0.0,
                at - 25.0,
                at + 25.0,
                255,
                2,
            )
            cv2.line(
                image, tuple(int(round(v)) for v in pin), tuple(int(round(v)) for v in end), 255, 2
            )
    else:
        spots = rim_spots(centre, tip + 4.0, int(rng.integers(0, 4)), rng.uniform(0, 6.3))
        image = render(spots, grey.shape, 4.0, 160.0, grey.astype(np.float32), 0.0, 0.0)
        if rim_pin == 'merged':
            raise ValueError("rim_pin='merged' is drawn on binary frames only")
    if border_blobs:  # outside the housing: one in a corner, a small one at the left edge
        corner = (rng.uniform(0.02, 0.05) * width, rng.uniform(0.02, 0.05) * height)
        edge = (rng.uniform(0.003, 0.01) * width, rng.uniform(0.3, 0.7) * height)
        for (x, y), r in ((corner, 5.8 * scale), (edge, 1.7 * max(scale, 1.0))):
            cv2.circle(image, (int(round(x)), int(round(y))), int(round(r)), 255, -1)
    if dark_pins:
        image = 255 - image
    if kind == 'colour':
        gains = rng.uniform([0.75, 0.95, 0.6], [0.95, 1.0, 0.8]).astype(np.float32)  # B, G, R
        image = np.clip(image[..., None] * gains, 0, 255).astype(np.uint8)
    return image, truth


#: Kinds of ``negative_frame``: frames that hold no pin lattice.
NEGATIVE_KINDS = ('noise', 'binary noise', 'glare', 'blob field', 'packed blob field')


def negative_frame(
    kind: str, n_markers: int = 127, rng: np.random.Generator | None = None, binary: bool = False
) -> np.ndarray:
    """A frame with no pin lattice that a reference check must refuse (mono8).

    'noise': uniform random grey; 'binary noise': random 0/255 speckle; 'glare': dark gel
    with bright crescents, patches and a few specks; 'blob field': exactly ``n_markers``
    pin-like blobs at uniform random places in the tip's disc; 'packed blob field': the same
    number at random but no closer than 0.8 of a lattice spacing (liquid-like, locally
    hexagonal almost everywhere). ``binary`` thresholds the blob fields to 0/255.
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    size = (256, 256) if binary else (480, 640)
    height, width = size
    if kind == 'noise':
        return rng.integers(0, 256, size, dtype=np.uint8)
    if kind == 'binary noise':
        return np.where(rng.random(size) < rng.uniform(0.05, 0.5), 255, 0).astype(np.uint8)
    centre = np.array([width, height]) / 2.0
    disc = 0.4 * min(height, width)
    if kind == 'glare':
        image = np.full(size, 20.0, np.float32)
        for _ in range(rng.integers(2, 6)):
            axes = tuple(int(v) for v in rng.uniform(10, 80, 2))
            cv2.ellipse(
                image,
                tuple(int(v) for v in centre + rng.uniform(-disc, disc, 2)),
                axes,
                rng.uniform(0, 180),
                0,
                rng.uniform(60, 360),
                float(rng.uniform(120, 255)),
                int(rng.integers(-1, 12)) or -1,
            )
        specks = centre + rng.uniform(-disc, disc, (int(rng.integers(0, 30)), 2))
        image = render(specks, size, 3.0, 150.0, image, 3.0, 3.0, rng=rng)
        return image
    if kind not in ('blob field', 'packed blob field'):
        raise ValueError(f'kind must be one of {NEGATIVE_KINDS}, got {kind!r}')
    spacing = disc * np.sqrt(np.pi / (n_markers * np.sqrt(3) / 2))  # a lattice's density
    least = 0.8 * spacing if kind == 'packed blob field' else 0.35 * spacing
    points = np.empty((0, 2))
    while len(points) < n_markers:
        candidate = rng.uniform(-disc, disc, 2)
        if np.hypot(*candidate) > disc:
            continue
        if len(points) and np.hypot(*(points - candidate).T).min() < least:
            least *= 0.999  # a dense packing may jam: relax very slowly
            continue
        points = np.vstack([points, candidate])
    radius = (0.17 if binary else 0.2) * spacing
    image = render(points + centre, size, radius, 180.0, 30.0, 0.7, 2.0, rng=rng)
    return np.where(image > 105, 255, 0).astype(np.uint8) if binary else image


#: Frame sizes (height, width) ``varied_sensor_frame`` draws: 128x128 to 640x480.
FRAME_SIZES = ((128, 128), (192, 192), (256, 256), (240, 320), (360, 480), (480, 640))

#: The closest two pins may sit (px) in a frame ``varied_sensor_frame`` draws, thresholded
#: (True) or a camera's (False, blurred more): a profile stronger than the frame resolves is
#: weakened to it (331 pins at 128x128 thresholded are nearly flat, as the issue-22 sets), and
#: a camera frame too small for even a flat lattice is drawn larger.
MIN_SPACING_PX = {True: 4.4, False: 6.5}


def varied_sensor_frame(
    rng: np.random.Generator,
    n_markers: int | None = None,
    tap: bool = False,
    noise_rng: np.random.Generator | None = None,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """A ``sensor_frame`` with everything drawn from ``rng``: pin count (127 or 331), kind,
    frame size (``FRAME_SIZES``), profile direction (squeezed: outer ring 0.7-1.4 rad; or
    spread 1.2-2.0x) and strength (weakened where the frame cannot resolve it, see
    ``MIN_SPACING_PX``), pin size law (area at the rim 0.5-4x the centre's), polarity,
    housing arcs, border blobs, a clipped rim pin, and with ``tap`` a contact displacing the
    pins by 0.1-0.3 spacings; ``noise_rng`` as ``sensor_frame``'s (another frame of the same
    sensor at rest); (image, true pins, what was drawn)."""
    n = int(rng.choice((127, 331))) if n_markers is None else n_markers
    kind = str(rng.choice(SENSOR_KINDS))
    rings = rings_for(n)
    least = MIN_SPACING_PX[kind == 'binary']
    sizes = [s for s in FRAME_SIZES if 0.36 * min(s) / rings >= least]
    size = sizes[int(rng.integers(len(sizes)))]
    outer = 0.36 * min(size)  # the smallest outer ring sensor_frame draws
    draw = {'n': n, 'kind': kind, 'size': size, 'dark': bool(rng.random() < 0.5)}
    if rng.random() < 0.5:
        # Squeezed: the rim's radial spacing outer / rings * angle / tan(angle) >= the limit.
        angles = np.linspace(0.2, 1.4, 25)
        radial = outer * angles / np.tan(angles) / rings
        top = angles[radial >= least].max()
        draw['angle'], draw['spread'] = float(rng.uniform(min(0.7, top), top)), None
    else:
        top = max(1.0, min(2.0, outer / (rings * least)))  # the centre's spacing
        draw['angle'], draw['spread'] = None, float(rng.uniform(min(1.2, top), top))
    draw['pin_growth'] = float(rng.uniform(0.5, 4.0))
    draw['arcs'] = int(rng.integers(2, 7))
    draw['border_blobs'] = bool(rng.random() < 0.7)
    draw['rim_pin'] = 'clipped' if rng.random() < 0.25 else None
    draw['tap'] = float(rng.uniform(0.1, 0.3)) if tap else 0.0
    image, truth = sensor_frame(
        n,
        kind,
        rng,
        draw['dark'],
        draw['rim_pin'],
        noise_rng,
        angle=draw['angle'],
        spread=draw['spread'],
        size=size,
        pin_growth=draw['pin_growth'],
        arcs=draw['arcs'],
        border_blobs=draw['border_blobs'],
        tap=draw['tap'],
    )
    return image, truth, draw

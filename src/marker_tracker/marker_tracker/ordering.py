"""Canonical marker order of a TacTip's hexagonal pin lattice, and the lattice test.

Index i must name the same physical pin in every session, data set and
restart, so the order is defined by the lattice itself, not by detection order:

1. Centre pin = the detection nearest ``centre_hint`` (default: the median of all
   detections), or of the next six nearest the one from which the lattice reaches the
   most pins (extra blobs on one side can pull the median a pin off). Ring 0.
2. Lattice coordinates (``lattice_coordinates``): every pin gets the hexagonal
   lattice position (a, b) it occupies, grown ring by ring from the centre pin. A
   position's image point is predicted by an affine map fitted to the pins
   already placed within two lattice steps of it, and the nearest unused
   detection within ``CAPTURE`` x the local pin spacing of that prediction takes
   it. It grows on the detections with the dome's radial squeeze undone
   (``rectified``: each pin moved to the radius of the same-rank pin of a flat
   lattice), so it never extrapolates the rim's compression (radial spacing 0.17
   of the centre's at 1.4 rad round the dome), where a distance-threshold
   neighbour graph breaks links and counts a pin one hop too far.
3. Ring k = the hexagonal distance of (a, b) from the centre (1 + 6 + 12 + ...
   pins: 127 = rings 0-6, 331 = rings 0-10).
4. Within a ring, along the ring counter-clockwise as seen in the image (from
   image +x towards image up, i.e. -y), starting at the ring's corner on the
   lattice axis nearest ``start_angle_deg`` (0 = image +x, 90 = image up). The
   walk is in lattice coordinates, so no pixel noise or compression can move a
   pin from the end of a ring to its start. This is sim_tactip's order
   (docs/sim_tactip.md: start at the sensor +x corner, go towards sensor +y,
   which the camera shows as image up), so simulated data sets and live tracking
   agree index for index.

When there are more detections than ``n_markers`` (glare, dust), the reference
keeps the ``n_markers`` with the lowest ring, ties broken by distance from the
centre pin; detections the lattice does not reach come last.
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.spatial import cKDTree

#: Pins closer than this x their nearest-neighbour distance are neighbours (for the lattice
#: axis near the centre, and ``correspondence``'s local neighbour graph).
NEIGHBOUR_FACTOR = 1.4

#: A detection takes a lattice position when it lies within this many local pin spacings of
#: the position's prediction (the nearest other pin is about one spacing away).
CAPTURE = 0.4

#: Lattice steps (a, b) of the six directions 0, 60, ..., 300 deg from the lattice axis.
HEX_STEPS = np.array([(1, 0), (0, 1), (-1, 1), (-1, 0), (0, -1), (1, -1)])

#: Two consecutive edges along one lattice line may differ in length by this factor at most
#: (the dome's compression changes smoothly; noise and glare blobs do not).
EDGE_RATIO = 1.8

#: A pin may sit at most this many edge lengths off the midpoint of its two neighbours along a
#: lattice line (lattice lines bend gently on the dome).
BEND = 0.35

#: The rings' mean edge lengths must change monotonically from the centre out, in either
#: direction (a dome seen from inside squeezes its rim on some sensors and spreads it on
#: others): a ring may go against the trend by this factor at most (pixel noise and jitter).
REVERSAL = 1.2

#: Consecutive rings' mean edge lengths may differ by this factor at most: the profile is
#: smooth (a rim spread or squeezed to 4x its radial spacing changes ring by ring by < 1.4).
RING_STEP = 1.6


class OrderingError(ValueError):
    """The detections cannot give a reference of the requested size."""


def nearest_neighbour_distances(points: np.ndarray) -> np.ndarray:
    """Distance from each point to its nearest other point."""
    distances, _ = cKDTree(points).query(points, k=2)
    return distances[:, 1]


def rings_for(n_markers: int) -> int:
    """The number of hexagonal rings around the centre that ``n_markers`` pins need."""
    rings = 0
    while 1 + 3 * rings * (rings + 1) < n_markers:
        rings += 1
    return rings


def hex_distance(coords: np.ndarray) -> np.ndarray:
    """Ring index of lattice coordinates (..., 2): steps from (0, 0) on the hexagonal lattice."""
    a, b = coords[..., 0], coords[..., 1]
    return (np.abs(a) + np.abs(b) + np.abs(a + b)) // 2


@functools.cache
def ring_walk(ring: int) -> np.ndarray:
    """(6 ring, 2) lattice coordinates of ring ``ring`` in canonical order (one (0, 0) for 0);
    read-only (cached)."""
    side, j = np.divmod(np.arange(max(6 * ring, 1)), max(ring, 1))
    walk = ring * HEX_STEPS[side % 6] + j[:, None] * HEX_STEPS[(side + 2) % 6]
    walk.flags.writeable = False
    return walk


def _grid(coords: np.ndarray, reach: int) -> np.ndarray:
    """A (2 reach + 1)^2 table of which row of ``coords`` sits at each lattice position
    (-1: none); position (a, b) is at [a + reach, b + reach]."""
    grid = np.full((2 * reach + 1, 2 * reach + 1), -1, np.int64)
    grid[coords[:, 0] + reach, coords[:, 1] + reach] = np.arange(len(coords))
    return grid


def _axis_vectors(theta: float) -> np.ndarray:
    """(2, 2) image vectors (columns) of lattice steps (1, 0) and (0, 1) for axis ``theta``."""
    return np.array(
        [[np.cos(theta), np.cos(theta + np.pi / 3)], [-np.sin(theta), -np.sin(theta + np.pi / 3)]]
    )


def lattice_direction(points: np.ndarray, centre: int, start: float) -> float:
    """The lattice axis (a ring-corner direction, radians) nearest ``start``.

    The hex orientation is the circular mean of 6 x the neighbour-edge angles of
    the 37 pins nearest the centre pin (rings 0-3, least distorted by the dome),
    which averages the noise of some hundred edges instead of trusting one ring-1 pin.
    """
    tree = cKDTree(points)
    _, inner = tree.query(points[centre], k=min(37, len(points)))
    inner = np.atleast_1d(inner)
    if len(inner) < 2:
        return start
    nn = nearest_neighbour_distances(points)
    k = min(7, len(points))
    distances, neighbours = tree.query(points[inner], k=k)
    edges = points[neighbours[:, 1:]] - points[inner][:, None, :]
    linked = distances[:, 1:] < NEIGHBOUR_FACTOR * nn[inner][:, None]
    angles = np.arctan2(-edges[..., 1], edges[..., 0])[linked]
    if angles.size == 0:
        return start
    axis = np.angle(np.mean(np.exp(6j * angles))) / 6.0
    turns = np.round((start - axis) / (np.pi / 3.0))
    return float(axis + turns * np.pi / 3.0)


#: Lattice offsets within two steps of a position (its neighbourhood for the local fit), the
#: six one step away first.
_NEAR = np.array(
    sorted(
        (
            (a, b)
            for a in range(-2, 3)
            for b in range(-2, 3)
            if 0 < hex_distance(np.array([a, b])) <= 2
        ),
        key=lambda q: hex_distance(np.array(q)),
    )
)

#: Marks a point the lattice does not reach in ``lattice_coordinates``.
UNREACHED = np.iinfo(np.int64).min


def lattice_coordinates(
    points: np.ndarray, centre: int, rings: int, theta: float = 0.0
) -> np.ndarray:
    """(n, 2) int lattice coordinates (a, b) of each point, grown from ``centre`` over ``rings``
    rings with the lattice axis near ``theta``; ``UNREACHED`` where the lattice does not
    reach.

    Grown twice: on the points with the dome's radial squeeze undone (``rectified``), and on
    the points as they are (for a lattice with a gap, which shifts every rank beyond it); the
    growth that places more pins wins, on a tie the one whose pins lie nearer the centre (it
    took no blob beyond the rim), then the rectified one."""
    points = np.asarray(points, dtype=np.float64)
    if len(points) < 2 or rings < 1:
        return _grow(points, centre, rings, theta)
    grown = [_grow(p, centre, rings, theta) for p in (rectified(points, centre, rings), points)]
    radius = np.hypot(*(points - points[centre]).T)

    def score(coords):  # more pins placed, then the tighter set (a blob beyond the rim left out)
        placed = coords[:, 0] != UNREACHED
        return int(placed.sum()), -float(radius[placed].sum())

    return max(grown, key=score)


def _grow(points: np.ndarray, centre: int, rings: int, theta: float) -> np.ndarray:
    """``lattice_coordinates`` grown on ``points`` as they are."""
    coords = np.full((len(points), 2), UNREACHED, np.int64)
    coords[centre] = 0
    if len(points) < 2 or rings < 1:
        return coords
    tree = cKDTree(points)
    spacing = float(np.median(tree.query(points[centre], k=min(7, len(points)))[0][1:]))
    seed = spacing * _axis_vectors(theta)
    size = 2 * rings + 5  # the grid of lattice positions, (0, 0) at its middle
    grid = np.full((size, size), -1, np.int64)
    grid[rings + 2, rings + 2] = centre
    used = [False] * len(points)
    used[centre] = True
    for ring in range(1, rings + 1):
        pending = ring_walk(ring)
        for _ in range(2):  # a position with too few placed neighbours gets a second try
            pending = _place(pending, points, tree, grid, rings + 2, used, seed)
            if not len(pending):
                break
    placed = np.argwhere(grid >= 0)
    coords[grid[placed[:, 0], placed[:, 1]]] = placed - (rings + 2)
    return coords


@functools.cache
def _lattice_radii(rings: int, count: int) -> np.ndarray:
    """Distances from the centre of a unit hexagonal lattice's pins: rings 0 to ``rings``
    ascending, then the rings beyond ascending ring by ring, ``count`` in all (at least);
    read-only (cached)."""
    steps = HEX_STEPS[:2].astype(np.float64) @ np.array([[1.0, 0.0], [0.5, np.sqrt(0.75)]])
    coords = np.vstack([ring_walk(k) for k in range(rings + 1)])
    radii = [np.sort(np.hypot(*(coords @ steps).T))]
    while sum(map(len, radii)) < count:
        rings += 1
        radii.append(np.sort(np.hypot(*(ring_walk(rings) @ steps).T)))
    radii = np.concatenate(radii)
    radii.flags.writeable = False
    return radii


#: Ranks averaged together in ``rectified``'s radial profile (about one ring's pins near the
#: centre), so pin jitter does not swap which ring a radius maps to.
PROFILE_WINDOW = 7


def rectified(points: np.ndarray, centre: int, rings: int) -> np.ndarray:
    """``points`` with any smooth monotone radial compression about ``centre`` undone (a
    lattice of ``rings`` rings, any further points beyond it).

    A dome squeezes its rim radially (the outer ring's radial spacing a fifth of the
    centre's at 1.4 rad) but keeps the pins' order by distance from the centre. So the
    k-th nearest pin is moved, along its ray from the centre, to the distance of the k-th
    nearest pin of a flat hexagonal lattice with the centre's spacing (a profile averaged
    over ``PROFILE_WINDOW`` ranks, interpolated): the rim comes out about as evenly spaced
    as the centre, where the local lattice growth never has to extrapolate a squeeze.
    """
    offsets = points - points[centre]
    # A tilted camera squashes the image along one axis; a hexagon's second moments are
    # isotropic under any radial squeeze, so whitening them undoes the tilt first.
    lattice = offsets[np.argsort(np.hypot(*offsets.T))[: 1 + 3 * rings * (rings + 1)]]
    values, vectors = np.linalg.eigh(lattice.T @ lattice / len(lattice))
    offsets = offsets @ vectors @ np.diag(np.sqrt(values.max() / np.maximum(values, 1e-12)))
    offsets = offsets @ vectors.T
    rho = np.hypot(*offsets.T)
    measured = np.sort(rho)
    flat = _lattice_radii(rings, len(points))[: len(points)]
    window = min(PROFILE_WINDOW, len(points))
    kernel = np.ones(window) / window
    measured = np.convolve(measured, kernel, mode='valid')
    flat = np.convolve(flat, kernel, mode='valid')
    inner = np.median(np.sort(rho)[1 : min(7, len(points))])  # the centre's spacing
    measured = np.concatenate([[0.0], measured])
    flat = np.concatenate([[0.0], flat])
    slope = (flat[-1] - flat[-2]) / max(measured[-1] - measured[-2], 1e-9)
    radius = np.interp(rho, measured, flat) + slope * np.maximum(rho - measured[-1], 0.0)
    scale = np.where(rho > 0, inner * radius / np.maximum(rho, 1e-12), 1.0)
    return points[centre] + offsets * scale[:, None]


def _place(targets, points, tree, grid, origin, used, seed) -> np.ndarray:
    """Give each lattice position in ``targets`` the detection its placed neighbourhood
    predicts (an affine fit to the placed pins within two steps); the targets left unplaced."""
    near = targets[:, None, :] + _NEAR[None] + origin  # (m, 18, 2) grid indices
    index = grid[near[..., 0], near[..., 1]]
    have = index >= 0
    count = have.sum(axis=1)
    weight = have.astype(np.float64)
    lattice = _NEAR[None].astype(np.float64)  # neighbour offsets from the target
    image = points[np.maximum(index, 0)]
    mean_q = (lattice * weight[..., None]).sum(axis=1) / np.maximum(count, 1)[:, None]
    mean_p = (image * weight[..., None]).sum(axis=1) / np.maximum(count, 1)[:, None]
    dq = (lattice - mean_q[:, None]) * weight[..., None]
    dp = (image - mean_p[:, None]) * weight[..., None]
    scatter = np.einsum('mki,mkj->mij', dq, dq)  # (m, 2, 2)
    cross = np.einsum('mki,mkj->mij', dp, dq)  # (m, 2, 2): image x lattice
    fit = (count >= 3) & (np.linalg.eigvalsh(scatter)[:, 0] >= 0.2)  # not all on one line
    linear = np.tile(seed, (len(targets), 1, 1))
    linear[fit] = cross[fit] @ np.linalg.inv(scatter[fit])
    # The target sits at offset 0: predicted = mean_p + linear (0 - mean_q).
    predicted = mean_p - np.einsum('mij,mj->mi', linear, mean_q)
    alone = ~fit & (count > 0)
    if alone.any():  # too few placed neighbours for a fit: the nearest, the centre's spacing
        first = np.argmax(have[alone], axis=1)
        base = image[alone, first]
        predicted[alone] = base - np.einsum('ij,mj->mi', seed, _NEAR[first].astype(np.float64))
    edges = np.einsum('mij,jk->mik', linear, HEX_STEPS[:3].T.astype(np.float64))
    local = np.hypot(edges[:, 0], edges[:, 1]).min(axis=1)
    distances, candidates = tree.query(predicted, k=min(3, len(points)))
    m = len(targets)
    reach = np.where(count > 0, CAPTURE * local, -1.0).tolist()
    near_d, near_i = (
        np.reshape(distances, (m, -1)).tolist(),
        np.reshape(candidates, (m, -1)).tolist(),
    )
    missed = []
    for t in range(m):  # candidates sorted by distance: take the nearest free one
        pairs = zip(near_d[t], near_i[t], strict=True)
        taken = next((i for d, i in pairs if d <= reach[t] and not used[i]), None)
        if taken is None:
            missed.append(t)
        else:
            used[taken] = True
            grid[targets[t, 0] + origin, targets[t, 1] + origin] = taken
    return targets[missed]


def ring_indices(points: np.ndarray, centre: int, rings: int | None = None) -> np.ndarray:
    """The hexagonal ring of each point around ``centre`` (``rings`` default: as many as
    ``len(points)`` pins fill); -1 where the lattice does not reach."""
    points = np.asarray(points, dtype=np.float64)
    rings = rings_for(len(points)) if rings is None else rings
    coords = lattice_coordinates(points, centre, rings, lattice_direction(points, centre, 0.0))
    reached = coords[:, 0] != UNREACHED
    return np.where(reached, hex_distance(np.where(reached[:, None], coords, 0)), -1)


def _walk_position(coords: np.ndarray) -> np.ndarray:
    """Position of each lattice coordinate along its ring's canonical walk."""
    ring = hex_distance(coords)
    reach = int(ring.max())
    position = np.full((2 * reach + 1, 2 * reach + 1), -1, np.int64)
    for k in range(reach + 1):
        walk = ring_walk(k)
        position[walk[:, 0] + reach, walk[:, 1] + reach] = np.arange(len(walk))
    return position[coords[:, 0] + reach, coords[:, 1] + reach]


def _grown(points, centre: int, n_markers: int, start_angle_deg: float):
    """(centre, lattice coordinates) of the lattice grown from ``centre``."""
    theta = lattice_direction(points, centre, np.deg2rad(start_angle_deg))
    return centre, lattice_coordinates(points, centre, rings_for(n_markers), theta)


def canonical_order(
    points: np.ndarray,
    n_markers: int,
    start_angle_deg: float = 0.0,
    centre_hint: tuple[float, float] | None = None,
) -> np.ndarray:
    """Indices into ``points`` of the ``n_markers`` reference pins, in canonical order."""
    points = np.asarray(points, dtype=np.float64)
    if n_markers < 2:
        raise OrderingError(f'n_markers must be >= 2, got {n_markers}')
    if len(points) < n_markers:
        raise OrderingError(f'found {len(points)} markers, the reference needs {n_markers}')
    hint = (
        np.median(points, axis=0)
        if centre_hint is None
        else np.asarray(centre_hint, dtype=np.float64)
    )
    nearest = np.argsort(np.hypot(*(points - hint).T))
    centre, coords = _grown(points, int(nearest[0]), n_markers, start_angle_deg)
    reached = coords[:, 0] != UNREACHED
    if reached.sum() < n_markers:  # glare on one side can pull the median a pin off the centre
        for other in nearest[1:7]:
            other, grown = _grown(points, int(other), n_markers, start_angle_deg)
            if (grown[:, 0] != UNREACHED).sum() > reached.sum():
                centre, coords, reached = other, grown, grown[:, 0] != UNREACHED
    safe = np.where(reached[:, None], coords, 0)
    radius = np.hypot(*(points - points[centre]).T)
    ring = np.where(reached, hex_distance(safe), np.iinfo(np.int64).max)
    chosen = np.lexsort((radius, ring))[:n_markers]
    walk = np.where(reached[chosen], _walk_position(safe[chosen]), 0)
    # Unreached detections keep their distance order at the end.
    key = np.where(reached[chosen], walk, np.argsort(np.argsort(radius[chosen])))
    return chosen[np.lexsort((key, ring[chosen]))]


#: Pin counts of full hexagonal lattices (rings 0..k: 1 + 3k(k+1)) that ``lattice_count``
#: reports: 37 to 397 (rings 3 to 11).
HEX_COUNTS = tuple(1 + 3 * k * (k + 1) for k in range(3, 12))


def lattice_count(points: np.ndarray, start_angle_deg: float = 0.0) -> tuple[int, str]:
    """The pin count of the full hexagonal lattice among ``points``, and how it was found.

    The lattice is grown from the detection nearest the median (or, when that places fewer
    rings, from one of the next six nearest) over as many rings as the points could fill;
    the count is 1 + 3k(k+1) for the largest k with rings 0..k all full. 0 when even ring
    ``HEX_COUNTS[0]`` needs is not full. The text names the first ring that is not full
    (a ring beyond the lattice holding nearly all its pins means a pin is missing: the
    caller should not trust a count one ring short).
    """
    points = np.asarray(points, dtype=np.float64)
    if len(points) < HEX_COUNTS[0]:
        return 0, f'{len(points)} blobs, fewer than the {HEX_COUNTS[0]} of the smallest lattice'
    rings = min(rings_for(len(points)), rings_for(HEX_COUNTS[-1]) + 1)  # noise: no more
    nearest = np.argsort(np.hypot(*(points - np.median(points, axis=0)).T))
    best = (-1, np.zeros(rings + 1, np.int64))
    for centre in nearest[:7]:
        theta = lattice_direction(points, int(centre), np.deg2rad(start_angle_deg))
        coords = lattice_coordinates(points, int(centre), rings, theta)
        reached = coords[:, 0] != UNREACHED
        counts = np.bincount(hex_distance(coords[reached]), minlength=rings + 2)
        full = counts[: rings + 1] == np.maximum(6 * np.arange(rings + 1), 1)
        k = int(np.argmin(full)) - 1 if not full.all() else rings
        if k > best[0]:
            best = (k, counts)
        if k == rings or k < 2:  # all the points can fill; or no lattice round the middle
            break
    k, counts = best
    if k < 3:
        return 0, f'rings 0-{max(k, 0)} full only, a pin lattice has at least 4 rings'
    count = 1 + 3 * k * (k + 1)
    if k + 1 < len(counts) and k + 1 <= rings:
        text = f'rings 0-{k} full ({count} pins), ring {k + 1} {counts[k + 1]} of {6 * (k + 1)}'
    else:
        text = f'rings 0-{k} full ({count} pins)'
    return count, text


def lattice_defect(points: np.ndarray) -> str | None:
    """Why ``points`` (centre pin first) are not a TacTip's hexagonal pin lattice, or None.

    What a real dome keeps and noise, glare or a random blob field cannot fake:

    - every pin takes a lattice position grown from the centre pin (each interior pin
      then has its six neighbours), and every ring inside the outermost is full (6k);
    - the map from lattice to image does not fold: every lattice triangle keeps its
      orientation;
    - spacing changes smoothly: consecutive edges along a lattice line differ by less
      than ``EDGE_RATIO``, lattice lines bend by less than ``BEND`` spacings at a pin,
      and the rings' mean spacings form a smooth monotone profile in either direction
      (spreading or squeezing towards the rim: against the trend by at most ``REVERSAL``,
      ring to ring by less than ``RING_STEP``).

    Exact graph-hop rings are not required: the dome's compression breaks them.
    """
    points = np.asarray(points, dtype=np.float64)
    n = len(points)
    rings = rings_for(n)
    coords = lattice_coordinates(points, 0, rings, lattice_direction(points, 0, 0.0))
    reached = coords[:, 0] != UNREACHED
    if not reached.all():
        return f'{int((~reached).sum())} of {n} markers are not linked to the lattice'
    ring = hex_distance(coords)
    counts = np.bincount(ring, minlength=rings + 1)
    full = rings if 1 + 3 * rings * (rings + 1) == n else rings - 1
    for k in range(full + 1):
        expected = 1 if k == 0 else 6 * k
        if counts[k] != expected:
            return f'ring {k} has {counts[k]} markers, a hexagonal lattice has {expected}'
    return _geometry_defect(points, coords)


def lattice_geometry(points: np.ndarray, coords: np.ndarray) -> dict[str, float]:
    """How far ``points`` at lattice ``coords`` stray from a smooth lattice (worst cases):

    - ``folds``: lattice triangles whose orientation the image reverses;
    - ``edge_ratio``: the largest ratio of two consecutive edges along a lattice line;
    - ``bend``: the largest distance of a pin from the midpoint of its two neighbours along
      a lattice line, in units of that line's local edge length;
    - ``profile``: the outermost ring's mean edge length over ring 1's (> 1: the rim spread,
      < 1: squeezed);
    - ``reversal``: the largest factor by which a ring's mean edge length goes against that
      trend (below the widest ring inside it when spreading, above the narrowest when
      squeezing);
    - ``ring_step``: the largest ratio of two consecutive rings' mean edge lengths.
    """
    reach = int(hex_distance(coords).max()) + 1
    grid = _grid(coords, reach)
    steps = [grid[coords[:, 0] + d[0] + reach, coords[:, 1] + d[1] + reach] for d in HEX_STEPS]
    folds = 0
    for j in (0, 1):  # the two triangles (q, q + d_j, q + d_(j+1)) of each lattice cell
        u, v = steps[j], steps[j + 1]
        ok = (u >= 0) & (v >= 0)
        eu, ev = points[u[ok]] - points[ok], points[v[ok]] - points[ok]
        folds += int((eu[:, 1] * ev[:, 0] - eu[:, 0] * ev[:, 1] <= 0).sum())  # CCW on screen
    ring = hex_distance(coords)
    edge = _edge_lengths(points, steps)
    mean = np.array([np.nanmean(edge[:, ring == k]) for k in range(1, int(ring.max()) + 1)])
    profile, reversal, step = float(mean[-1] / mean[0]), 1.0, 1.0
    if len(mean) > 1:
        step = float(np.exp(np.abs(np.diff(np.log(mean))).max()))
        # Against the trend: a ring below the widest inside it (spreading), above the
        # narrowest (squeezing).
        trend = mean if profile >= 1.0 else 1.0 / mean
        reversal = float((np.maximum.accumulate(trend)[:-1] / trend[1:]).max())
    centre = int(np.flatnonzero(ring == 0)[0])
    points = rectified(points, centre, int(ring.max()))  # the dome's squeeze undone
    edge = _edge_lengths(points, steps)
    edge_ratio, bend = 1.0, 0.0
    for j in range(3):
        back, forward = edge[j + 3], edge[j]
        both = np.flatnonzero(np.isfinite(back) & np.isfinite(forward))
        if not len(both):
            continue
        ratio = np.maximum(back[both] / forward[both], forward[both] / back[both])
        edge_ratio = max(edge_ratio, float(ratio.max()))
        middle = 0.5 * (points[steps[j][both]] + points[steps[j + 3][both]])
        off = np.hypot(*(points[both] - middle).T) / (0.5 * (back[both] + forward[both]))
        bend = max(bend, float(off.max()))
    return {
        'folds': folds,
        'edge_ratio': edge_ratio,
        'bend': bend,
        'profile': profile,
        'reversal': reversal,
        'ring_step': step,
    }


def _edge_lengths(points: np.ndarray, steps: list[np.ndarray]) -> np.ndarray:
    """(6, n) length of each pin's edge along each lattice direction (NaN: no neighbour)."""
    edge = np.full((6, len(points)), np.nan)
    for j, step in enumerate(steps):
        ok = step >= 0
        edge[j, ok] = np.hypot(*(points[step[ok]] - points[ok]).T)
    return edge


def _geometry_defect(points: np.ndarray, coords: np.ndarray) -> str | None:
    """The fold, edge-ratio, bend and growth tests of ``lattice_defect``."""
    worst = lattice_geometry(points, coords)
    if worst['folds']:
        return f'the lattice folds over at {worst["folds"]} triangles'
    if worst['edge_ratio'] > EDGE_RATIO:
        return (
            f'neighbouring pin spacings differ by a factor of {worst["edge_ratio"]:.2f}, '
            f'a pin lattice by less than {EDGE_RATIO}'
        )
    if worst['bend'] > BEND:
        return (
            f'a pin sits {worst["bend"]:.2f} spacings off the line of its neighbours, '
            f'a pin lattice less than {BEND}'
        )
    if worst['reversal'] > REVERSAL:
        way = 'spreads' if worst['profile'] >= 1.0 else 'squeezes'
        return (
            f'the spacing {way} towards the rim but one ring goes {worst["reversal"]:.2f} times '
            f'against that, a dome changes it monotonically (within {REVERSAL})'
        )
    if worst['ring_step'] > RING_STEP:
        return (
            f'two neighbouring rings are spaced {worst["ring_step"]:.2f} times apart, a dome '
            f'changes the spacing smoothly (less than {RING_STEP} ring to ring)'
        )
    return None

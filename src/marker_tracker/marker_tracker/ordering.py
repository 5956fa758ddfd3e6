"""Canonical marker order of a TacTip's hexagonal pin lattice.

Index i must name the same physical pin in every session, data set and
restart, so the order is defined by the lattice itself, not by detection order:

1. Centre pin = the detection nearest ``centre_hint`` (default: the median of all
   detections). Ring 0.
2. Neighbour graph: pins i, j are neighbours when their distance is below
   ``NEIGHBOUR_FACTOR`` x the geometric mean of their nearest-neighbour distances
   (local, so the compressed lattice near the rim of the dome still links up
   while second neighbours, at sqrt(3) spacings, do not).
3. Ring k = graph hops from the centre. In a hex lattice this is the hexagonal
   ring index (1 + 6 + 12 + ... pins: 127 = rings 0-6, 331 = rings 0-10).
4. Within a ring, by angle about the centre pin, counter-clockwise as seen in
   the image (from image +x towards image up, i.e. -y), starting at the lattice
   axis (ring-corner direction) nearest ``start_angle_deg`` (0 = image +x, 90 =
   image up). This is sim_tactip's order (docs/sim_tactip.md: start at the
   sensor +x corner, go towards sensor +y, which the camera shows as image up),
   so simulated data sets and live tracking agree index for index. The cut is placed half a pin gap
   before that direction, so no pin sits near it and noise cannot move a pin from the end of a ring
   to its start.

When there are more detections than ``n_markers`` (glare, dust), the reference
keeps the ``n_markers`` with the fewest hops, ties broken by distance from the
centre pin; detections not connected to the centre pin come last.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from scipy.spatial import cKDTree

NEIGHBOUR_FACTOR = 1.4


class OrderingError(ValueError):
    """The detections cannot give a reference of the requested size."""


def nearest_neighbour_distances(points: np.ndarray) -> np.ndarray:
    """Distance from each point to its nearest other point."""
    distances, _ = cKDTree(points).query(points, k=2)
    return distances[:, 1]


def ring_indices(points: np.ndarray, centre: int) -> np.ndarray:
    """Graph hops from ``centre`` over the local neighbour graph; -1 where unreachable."""
    nn = nearest_neighbour_distances(points)
    tree = cKDTree(points)
    candidates = tree.query_ball_point(points, r=NEIGHBOUR_FACTOR * np.sqrt(nn * nn.max()))
    hops = np.full(len(points), -1, dtype=np.int64)
    hops[centre] = 0
    queue = deque([centre])
    while queue:
        i = queue.popleft()
        for j in candidates[i]:
            if hops[j] >= 0:
                continue
            if np.hypot(*(points[j] - points[i])) < NEIGHBOUR_FACTOR * np.sqrt(nn[i] * nn[j]):
                hops[j] = hops[i] + 1
                queue.append(j)
    return hops


def lattice_direction(points: np.ndarray, hops: np.ndarray, start: float) -> float:
    """The lattice axis (a ring-corner direction, radians) nearest ``start``.

    The hex orientation is the circular mean of 6 x the neighbour-edge angles of
    the inner rings (hops <= 3, least distorted by the dome), which averages the
    noise of some hundred edges instead of trusting one ring-1 pin.
    """
    inner = np.flatnonzero((hops >= 0) & (hops <= 3))
    if len(inner) < 2:
        return start
    nn = nearest_neighbour_distances(points)
    k = min(7, len(points))
    distances, neighbours = cKDTree(points).query(points[inner], k=k)
    edges = points[neighbours[:, 1:]] - points[inner][:, None, :]
    linked = distances[:, 1:] < NEIGHBOUR_FACTOR * nn[inner][:, None]
    angles = np.arctan2(-edges[..., 1], edges[..., 0])[linked]
    if angles.size == 0:
        return start
    axis = np.angle(np.mean(np.exp(6j * angles))) / 6.0
    turns = np.round((start - axis) / (np.pi / 3.0))
    return float(axis + turns * np.pi / 3.0)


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
    centre = int(np.argmin(np.hypot(*(points - hint).T)))
    hops = ring_indices(points, centre)
    radius = np.hypot(*(points - points[centre]).T)
    unreachable = hops < 0
    ring = np.where(unreachable, np.iinfo(np.int64).max, hops)
    chosen = np.lexsort((radius, ring))[:n_markers]

    rel = points[chosen] - points[centre]
    angle = np.arctan2(-rel[:, 1], rel[:, 0])  # counter-clockwise on screen
    ring_chosen = ring[chosen]
    theta0 = lattice_direction(points, hops, np.deg2rad(start_angle_deg))
    key = np.zeros(len(chosen))
    for k in np.unique(ring_chosen):
        members = ring_chosen == k
        half_gap = np.pi / members.sum()
        key[members] = np.mod(angle[members] - theta0 + half_gap, 2 * np.pi)
    return chosen[np.lexsort((key, ring_chosen))]

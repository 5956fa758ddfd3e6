#!/usr/bin/env python3
"""Benchmark of ``detect --suggest`` and the reference check on frames like real TacTips'.

Positives: ``synthetic.sensor_frame`` for 127 and 331 pins, in colour (640x480 BGR), grey
and thresholded 0/255 (256x256, pins of 3-4 px, housing arcs), bright and dark pins, with
and without one clipped rim pin, ``--seeds`` seeds each (dome compression, rotation,
offset, tilt, pin size, noise, blur drawn per seed; the outer ring 0.7-1.4 rad round the
dome, 331 pins 0.7-1.3 in camera frames and 0.7-1.2 thresholded). Each frame is a success when
``suggest_config`` finds exactly N markers, every one within 0.3 spacings of a distinct true
pin, with the polarity of the frame, and the reference is accepted: a ``MarkerTracker``
given the detections of that frame and of a second frame of the same sensor (new pixel
noise) with the suggested configuration is tracking. One merged rim pin (a pin joined to a
housing arc, N - 1 compact blobs) is counted apart: it must be refused, never accepted with
a wrong marker.

Negatives (``synthetic.negative_frame``): uniform noise, 0/255 speckle, glare, a random
field of exactly N pin-like blobs and a packed (liquid-like) one, grey and thresholded,
for N = 127 and 331, ``--negatives`` seeds each. A negative is accepted when
``suggest_config`` returns a configuration, or when the tracker with the default detector
(or with the detections at several thresholds) takes it as its reference. Goal: 0.

Compression sweeps, by the outer ring's angle 1.0-1.4 rad: bare lattices (20 seeds, no
image) and realistic frames of every kind at that angle (``--seeds`` each, either polarity).

Run: .venv/bin/python benchmarks/detection_real_frames.py [--seeds 6] [--negatives 14].
Last line: JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), '..'))
for _pkg in ('marker_tracker', 'tactile_common'):
    sys.path.insert(0, os.path.join(ROOT, 'src', _pkg))

import cv2  # noqa: E402
import numpy as np  # noqa: E402
from marker_tracker.detection import DetectorConfig, MarkerDetector  # noqa: E402
from marker_tracker.ordering import (  # noqa: E402
    UNREACHED,
    canonical_order,
    lattice_coordinates,
    lattice_defect,
    lattice_direction,
    lattice_geometry,
    rings_for,
)
from marker_tracker.suggest import SuggestError, suggest_config  # noqa: E402
from marker_tracker.synthetic import (  # noqa: E402
    NEGATIVE_KINDS,
    SENSOR_KINDS,
    dome_positions,
    negative_frame,
    sensor_frame,
)
from marker_tracker.tracking import MarkerTracker  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402
from tqdm import tqdm  # noqa: E402


def grey(image: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image


def reference_accepted(n: int, frames: list[np.ndarray], config: DetectorConfig) -> bool:
    """Whether the tracker builds its reference from these no-contact frames."""
    detector, tracker = MarkerDetector(config), MarkerTracker(n, reference_frames=len(frames))
    states = [tracker.update(detector.detect(grey(frame))).state for frame in frames]
    return states[-1] == 'tracking'


def coordinates(points: np.ndarray, n: int) -> np.ndarray:
    """Lattice coordinates of ``points`` (centre first), as ``lattice_defect`` grows them."""
    return lattice_coordinates(points, 0, rings_for(n), lattice_direction(points, 0, 0.0))


def placed_share(image: np.ndarray, n: int) -> float:
    """The largest share of N that the lattice growth places among a frame's detections."""
    best = 0.0
    for threshold in (8.0, 32.0, 96.0):
        points = MarkerDetector(DetectorConfig(threshold=threshold, downscale=1)).detect(image)
        if len(points) >= n:
            ordered = points[canonical_order(points, n)]
            best = max(best, float((coordinates(ordered, n)[:, 0] != UNREACHED).mean()))
    return best


def positive(n, kind, dark, rim_pin, seed, angle=None) -> dict:
    """One realistic frame (outer ring at ``angle`` rad, default drawn): what --suggest found
    and whether the reference is accepted."""
    image, truth = sensor_frame(n, kind, np.random.default_rng(seed), dark, rim_pin, angle=angle)
    again, _ = sensor_frame(
        n,
        kind,
        np.random.default_rng(seed),
        dark,
        rim_pin,
        np.random.default_rng(seed + 10**6),
        angle,
    )
    started = time.perf_counter()
    try:
        found = suggest_config(image, n)
    except SuggestError as error:
        return {'exact': False, 'accepted': False, 'reason': str(error)}
    seconds = time.perf_counter() - started
    tree = cKDTree(truth)
    spacing = tree.query(truth, k=2)[0][:, 1]
    distance, index = tree.query(found.markers)
    placed = len(set(index.tolist())) == n and bool((distance < 0.3 * spacing[index]).all())
    exact = found.found == n and placed and found.config.invert == dark
    accepted = exact and reference_accepted(n, [image, again], found.config)
    geometry = lattice_geometry(found.markers, coordinates(found.markers, n))
    return {
        'exact': exact,
        'accepted': accepted,
        'seconds': seconds,
        'reason': found.polarity,
        'geometry': geometry,
    }


def negative_accepted(image: np.ndarray, n: int) -> str | None:
    """How a negative frame got accepted ('suggest', 'tracker'), or None when refused."""
    try:
        suggest_config(image, n)
        return 'suggest'
    except SuggestError:
        pass
    for threshold in (8.0, 32.0, 96.0):
        config = DetectorConfig(threshold=threshold, downscale=1, min_area=2)
        if reference_accepted(n, [image], config):
            return 'tracker'
    return None


#: Outer-ring angles (rad round the dome) of the sweeps; the real 127-pin TacTip is near 1.4.
ANGLES = (1.0, 1.1, 1.2, 1.3, 1.4)


def compression_sweep(seeds: int = 20) -> dict[str, float]:
    """Share of pin lattices (no image: centres with 3 % dome jitter, a camera tilt squashing one
    axis to 0.94-1 and 0.2 px noise) taken as a reference with every pin in its ring, by how far
    round the dome the outer ring sits: where the check's limit is."""
    shares = {}
    for n in (127, 331):
        ring = np.concatenate([[0]] + [[k] * 6 * k for k in range(1, rings_for(n) + 1)])
        for angle in ANGLES:
            accepted = 0
            for seed in range(seeds):
                rng = np.random.default_rng(seed)
                dome = 100.0 / np.sin(angle)
                spacing = dome * angle / rings_for(n)
                jitter = rng.normal(0.0, 0.03 * spacing, (n, 2))
                truth = dome_positions(
                    n, (128.0, 128.0), spacing, dome, rng.uniform(0, 60), jitter
                )
                tilt = rng.uniform(0.0, np.pi)
                axis = np.array([np.cos(tilt), np.sin(tilt)])
                squash = 1.0 - rng.uniform(0.94, 1.0)
                truth -= squash * ((truth - 128.0) @ axis)[:, None] * axis
                points = truth + rng.normal(0.0, 0.2, truth.shape)
                order = canonical_order(points, n)
                rings_right = bool((ring[order] == ring).all())
                accepted += rings_right and lattice_defect(points[order]) is None
            shares[f'{n}@{angle:.1f}rad'] = accepted / seeds
    return shares


def squeezed_frames(seeds: int) -> dict[str, float]:
    """Share of realistic frames (all kinds and polarities) accepted as ``positive`` counts it,
    at each outer-ring angle ``sensor_frame`` draws for that pin count and kind."""
    shares = {}
    jobs = [
        (n, kind, angle)
        for n in (127, 331)
        for kind in SENSOR_KINDS
        for angle in ANGLES
        if n < 200 or angle <= (1.2 if kind == 'binary' else 1.3)
    ]
    for n, kind, angle in tqdm(jobs, desc='squeezed frames', unit='variant'):
        accepted = [
            positive(n, kind, seed % 2 == 1, None, seed, angle)['accepted']
            for seed in range(seeds)
        ]
        shares[f'{n} {kind}@{angle:.1f}rad'] = sum(accepted) / seeds
    return shares


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--seeds', type=int, default=6, help='seeds per realistic variant')
    parser.add_argument('--negatives', type=int, default=14, help='seeds per negative kind')
    args = parser.parse_args()
    cv2.setNumThreads(1)
    variants = [
        (n, kind, dark, rim)
        for n in (127, 331)
        for kind in SENSOR_KINDS
        for dark in (False, True)
        for rim in (None, 'clipped')
    ]
    results = {}
    jobs = [(v, seed) for v in variants for seed in range(args.seeds)]
    for (n, kind, dark, rim), seed in tqdm(jobs, desc='realistic frames', unit='frame'):
        results.setdefault((n, kind), []).append(positive(n, kind, dark, rim, seed))
    print('Realistic frames: --suggest finds exactly N (and the reference is accepted)')
    print(f'{"pins":>5} {"kind":>7} {"frames":>7} {"exact N":>8} {"accepted":>9} {"s/frame":>8}')
    failures = []
    for (n, kind), rows in sorted(results.items()):
        exact = sum(r['exact'] for r in rows)
        accepted = sum(r['accepted'] for r in rows)
        seconds = np.median([r['seconds'] for r in rows if 'seconds' in r] or [np.nan])
        print(f'{n:>5} {kind:>7} {len(rows):>7} {exact:>8} {accepted:>9} {seconds:>8.2f}')
        failures += [f'{n} {kind}: {r["reason"]}' for r in rows if not r['accepted']]
    for failure in failures[:10]:
        print('  refused:', failure[:300])
    positives = [r for rows in results.values() for r in rows]

    merged = []
    for n in (127, 331):
        for seed in tqdm(range(args.seeds), desc=f'merged rim pin, {n}', unit='frame'):
            image, _ = sensor_frame(n, 'binary', np.random.default_rng(seed), False, 'merged')
            merged.append(negative_accepted(image, n))
    print(
        f'One rim pin merged with a housing arc (N - 1 compact blobs): '
        f'{sum(m is not None for m in merged)} of {len(merged)} accepted (goal 0: refused)'
    )

    negatives = {}
    jobs = [
        (kind, n, binary, seed)
        for kind in NEGATIVE_KINDS
        for n in (127, 331)
        for binary in (False, True)
        for seed in range(args.negatives)
        if not (kind in ('noise', 'binary noise') and binary)  # noise is one kind each
    ]
    placed = 0.0
    for kind, n, binary, seed in tqdm(jobs, desc='negatives', unit='frame'):
        image = negative_frame(kind, n, np.random.default_rng(seed), binary)
        negatives.setdefault(kind, []).append(negative_accepted(image, n))
        placed = max(placed, placed_share(image, n))
    print('Negatives: accepted by --suggest or as the tracker reference (goal 0)')
    for kind, rows in negatives.items():
        print(f'  {kind:>18}: {sum(r is not None for r in rows)} of {len(rows)}')
    total_negatives = sum(len(rows) for rows in negatives.values())
    accepted_negatives = sum(r is not None for rows in negatives.values() for r in rows)
    print(f'  {"all":>18}: {accepted_negatives} of {total_negatives}')
    worst = {
        key: max(r['geometry'][key] for r in positives if 'geometry' in r)
        for key in ('folds', 'edge_ratio', 'bend', 'reversal', 'ring_step')
    }
    print(
        'Margins: worst realistic frame: folds {folds}, edge ratio {edge_ratio:.2f} (limit '
        '1.8), bend {bend:.2f} (0.35), ring profile reversal {reversal:.2f} (1.2), ring '
        'step {ring_step:.2f} (1.6)'.format(**worst)
    )
    print(f'  most of N placed by the lattice growth in any negative: {placed:.0%}')
    summary = {
        'realistic_frames': len(positives),
        'exact_n_share': sum(r['exact'] for r in positives) / len(positives),
        'accepted_share': sum(r['accepted'] for r in positives) / len(positives),
        'suggest_s_median': float(
            np.median([r['seconds'] for r in positives if 'seconds' in r] or [np.nan])
        ),
        'merged_rim_pin_accepted': sum(m is not None for m in merged),
        'merged_rim_pin_frames': len(merged),
        'negatives': total_negatives,
        'negatives_accepted': accepted_negatives,
        'worst_edge_ratio': worst['edge_ratio'],
        'worst_bend': worst['bend'],
        'worst_reversal': worst['reversal'],
        'worst_ring_step': worst['ring_step'],
        'negative_most_placed': placed,
    }
    sweep = compression_sweep()
    print('Compression: share of bare lattices accepted (rings right), by the outer ring angle')
    print('  ' + ', '.join(f'{key} {share:.0%}' for key, share in sweep.items()))
    summary['compression_sweep_accepted'] = sweep
    frames = squeezed_frames(args.seeds)
    print('Compression: share of realistic frames accepted, by the outer ring angle')
    print('  ' + ', '.join(f'{key} {share:.0%}' for key, share in frames.items()))
    summary['squeezed_frames_accepted'] = frames
    print(json.dumps(summary))


if __name__ == '__main__':
    main()

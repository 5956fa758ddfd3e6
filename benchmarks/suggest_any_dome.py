#!/usr/bin/env python3
"""Benchmark of ``suggest_detector`` on any dome, without the pin count (issue 22).

Positives: ``synthetic.varied_sensor_frame``, one seed each: 127 or 331 pins; colour, grey or
0/255; 128x128 to 640x480; the rim squeezed (outer ring 0.7-1.4 rad round the dome) or spread
(1.2-2x the centre's spacing), weakened where the frame cannot resolve it (331 pins at
128x128: nearly flat); pin area at the rim 0.5-4x the centre's; either polarity; 2-6 housing
arcs, border blobs, a clipped rim pin. A frame is a success when ``suggest_detector`` with no
count finds the count, exactly that many markers, each within 0.3 spacings of a distinct true
pin, the frame's polarity, and the tracker accepts the reference from that frame and a second
one of the same sensor (new pixel noise). The same frames with the count given are counted
too. The issue-22 frame (spreading 1.73x, pin area 3.5x, six arcs, a corner and an edge blob)
is swept over ``--issue22`` seeds; tap frames (pins pushed 0.1-0.3 spacings by a contact) over
``--taps`` seeds (found and counted; a tracker reference is not asked of a tap).

Negatives: ``synthetic.negative_frame`` of every kind, grey and 0/255, 127 and 331 pins,
``--negatives`` seeds: accepted when ``suggest_detector`` returns with no count, or with the
count given, or the tracker takes it (``detection_real_frames.negative_accepted``). Goal 0.

Run: .venv/bin/python benchmarks/suggest_any_dome.py [--frames 100] [--taps 40]
[--issue22 20] [--negatives 14]. Last line: JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections import Counter

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), '..'))
for _pkg in ('marker_tracker', 'tactile_common'):
    sys.path.insert(0, os.path.join(ROOT, 'src', _pkg))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import cv2  # noqa: E402
import numpy as np  # noqa: E402
from detection_real_frames import negative_accepted, reference_accepted  # noqa: E402
from marker_tracker.suggest import SuggestError, suggest_detector  # noqa: E402
from marker_tracker.synthetic import (  # noqa: E402
    NEGATIVE_KINDS,
    negative_frame,
    sensor_frame,
    varied_sensor_frame,
)
from scipy.spatial import cKDTree  # noqa: E402
from tqdm import tqdm  # noqa: E402


def judged(image, truth, n, dark, markers=None):
    """(success without the tracker, the Suggestion or the refusal text, seconds)."""
    started = time.perf_counter()
    try:
        found = suggest_detector(image, markers)
    except SuggestError as error:
        return False, str(error), time.perf_counter() - started
    seconds = time.perf_counter() - started
    tree = cKDTree(truth)
    spacing = tree.query(truth, k=2)[0][:, 1]
    distance, index = tree.query(found.markers)
    placed = len(set(index.tolist())) == n and bool((distance < 0.3 * spacing[index]).all())
    right = found.n_markers == n and found.found == n and placed and found.config.invert == dark
    return right, found, seconds


def varied(seeds: int) -> tuple[list[dict], list[str]]:
    rows, failures = [], []
    for seed in tqdm(range(seeds), desc='varied frames', unit='frame'):
        image, truth, drawn = varied_sensor_frame(np.random.default_rng(seed))
        again, _, _ = varied_sensor_frame(
            np.random.default_rng(seed), noise_rng=np.random.default_rng(seed + 10**6)
        )
        n, dark = drawn['n'], drawn['dark']
        right, found, seconds = judged(image, truth, n, dark)
        accepted = right and reference_accepted(n, [image, again], found.config)
        given, _, _ = judged(image, truth, n, dark, n)
        rows.append({**drawn, 'auto': accepted, 'count': right, 'given': given, 's': seconds})
        if not accepted:
            what = found if isinstance(found, str) else f'{found.n_markers} pins, {found.found}'
            failures.append(f'seed {seed} {drawn}: {str(what)[:200]}')
    return rows, failures


def issue22(seeds: int) -> int:
    accepted = 0
    for seed in tqdm(range(seeds), desc='issue-22 frames', unit='frame'):
        frames = [
            sensor_frame(
                127,
                'binary',
                np.random.default_rng(seed),
                noise_rng=np.random.default_rng(seed + k),
                spread=1.73,
                pin_growth=3.5,
                arcs=6,
                border_blobs=True,
            )
            for k in (0, 10**6)
        ]
        (image, truth), (again, _) = frames
        right, found, _ = judged(image, truth, 127, False)
        accepted += right and reference_accepted(127, [image, again], found.config)
    return accepted


def taps(seeds: int) -> tuple[list[bool], list[str]]:
    results, failures = [], []
    for seed in tqdm(range(seeds), desc='tap frames', unit='frame'):
        image, truth, drawn = varied_sensor_frame(np.random.default_rng(seed), tap=True)
        right, found, _ = judged(image, truth, drawn['n'], drawn['dark'])
        results.append(right)
        if not right:
            what = found if isinstance(found, str) else f'{found.n_markers} pins, {found.found}'
            failures.append(f'seed {seed} tap {drawn["tap"]:.2f}: {str(what)[:160]}')
    return results, failures


def negatives(seeds: int) -> dict[str, list]:
    out = {}
    jobs = [
        (kind, n, binary, seed)
        for kind in NEGATIVE_KINDS
        for n in (127, 331)
        for binary in (False, True)
        for seed in range(seeds)
        if not (kind in ('noise', 'binary noise') and binary)
    ]
    for kind, n, binary, seed in tqdm(jobs, desc='negatives', unit='frame'):
        image = negative_frame(kind, n, np.random.default_rng(seed), binary)
        try:
            suggest_detector(image)
            how = 'suggest, no count'
        except SuggestError:
            how = negative_accepted(image, n)
        out.setdefault(kind, []).append(how)
    return out


def share_by(rows, key, value) -> str:
    groups = {}
    for row in rows:
        groups.setdefault(value(row), []).append(row[key])
    return ', '.join(f'{g} {sum(v)}/{len(v)}' for g, v in sorted(groups.items()))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--frames', type=int, default=100, help='varied frames (one seed each)')
    parser.add_argument('--taps', type=int, default=40, help='varied tap frames')
    parser.add_argument('--issue22', type=int, default=20, help='seeds of the issue-22 frame')
    parser.add_argument('--negatives', type=int, default=14, help='seeds per negative kind')
    args = parser.parse_args()
    cv2.setNumThreads(1)
    rows, failures = varied(args.frames)
    auto = sum(r['auto'] for r in rows)
    print(f'Varied frames, no count given: {auto} of {len(rows)} counted right, exactly N on the')
    print('  true pins with the polarity, and the reference accepted')
    print(
        f'  count found right: {sum(r["count"] for r in rows)}; with the count given: '
        f'{sum(r["given"] for r in rows)} of {len(rows)}'
    )
    print('  by pins:', share_by(rows, 'auto', lambda r: r['n']))
    print('  by kind:', share_by(rows, 'auto', lambda r: r['kind']))
    print('  by size:', share_by(rows, 'auto', lambda r: f'{r["size"][1]}x{r["size"][0]}'))
    print(
        '  by profile:',
        share_by(rows, 'auto', lambda r: 'squeezed' if r['spread'] is None else 'spread'),
    )
    print(
        '  by pin area at the rim:',
        share_by(
            rows,
            'auto',
            lambda r: '<1x' if r['pin_growth'] < 1 else '1-2x' if r['pin_growth'] < 2 else '2-4x',
        ),
    )
    spreads = [r['spread'] for r in rows if r['spread'] is not None]
    angles = [r['angle'] for r in rows if r['angle'] is not None]
    print(
        f'  drawn: spread {min(spreads, default=0):.2f}-{max(spreads, default=0):.2f}x, '
        f'squeeze {min(angles, default=0):.2f}-{max(angles, default=0):.2f} rad, pin area '
        f'{min(r["pin_growth"] for r in rows):.2f}-{max(r["pin_growth"] for r in rows):.2f}x'
    )
    seconds = float(np.median([r['s'] for r in rows]))
    print(f'  suggest_detector with no count: median {seconds:.2f} s per frame')
    for failure in failures[:10]:
        print('  failed:', failure)
    accepted22 = issue22(args.issue22)
    print(
        f'Issue-22 frame (spreading 1.73x, pin area 3.5x, 6 arcs, border blobs): '
        f'{accepted22} of {args.issue22} counted and accepted'
    )
    tapped, tap_failures = taps(args.taps)
    print(
        f'Tap frames (pins pushed 0.1-0.3 spacings), no count: {sum(tapped)} of '
        f'{len(tapped)} counted right, exactly N on the true pins'
    )
    for failure in tap_failures[:10]:
        print('  failed:', failure)
    refused = negatives(args.negatives)
    total = sum(len(v) for v in refused.values())
    taken = [how for v in refused.values() for how in v if how is not None]
    print(
        f'Negatives: {len(taken)} of {total} accepted (goal 0) '
        f'{dict(Counter(taken)) if taken else ""}'
    )
    for kind, hows in refused.items():
        print(f'  {kind:>18}: {sum(h is not None for h in hows)} of {len(hows)}')
    print(
        json.dumps(
            {
                'varied_frames': len(rows),
                'varied_auto_accepted': auto,
                'varied_count_right': sum(r['count'] for r in rows),
                'varied_given_right': sum(r['given'] for r in rows),
                'suggest_auto_s_median': seconds,
                'issue22_frames': args.issue22,
                'issue22_accepted': accepted22,
                'tap_frames': len(tapped),
                'tap_right': sum(tapped),
                'negatives': total,
                'negatives_accepted': len(taken),
            }
        )
    )


if __name__ == '__main__':
    main()

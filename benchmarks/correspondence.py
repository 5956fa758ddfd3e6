#!/usr/bin/env python3
"""Benchmark of single-frame correspondence (marker_tracker.correspondence) against the baseline.

Frames: sim_tactip's skin model (``TacTipSim.tap_batch``: random stimulus 1-9,
position +-15 mm, orientation +-90 deg, depth 1-5 mm, one frame's marker noise
0.8 px) plus a random whole-skin motion: a shift uniform over the disc of
``--max-shift`` (1.5) marker spacings and a rotation uniform in +-``--max-rotation``
(10) deg about the tip axis (the camera's principal point), drawn by sim_tactip's
renderer and detected with the default detector. The reference is built the way
the tracker builds it, from five rendered no-contact frames.

Ground truth: a detection belongs to the marker whose true centre is nearest,
within 0.35 spacings; a marker with such a detection is "detectable" (markers
pushed out of the frame or merged are not). A matched pair is correct when the
detection belongs to the marker, wrong otherwise. Figures: matched correctly
(% of detectable markers), wrong pairs, lost, refused frames, milliseconds per
frame for the correspondence alone (CPU time of this process, which other
processes on a shared machine do not inflate, and wall-clock) and for
detection (one core, OpenCV single threaded), and the same for the baseline,
plain gated one-to-one assignment (half a spacing, the tracker's gate) of the
detections to the reference.

Run: .venv/bin/python benchmarks/correspondence.py [--frames 10000]. Last line: JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), '..'))
for _pkg in ('marker_tracker', 'sim_tactip', 'tactile_common'):
    sys.path.insert(0, os.path.join(ROOT, 'src', _pkg))

import cv2  # noqa: E402
import numpy as np  # noqa: E402
from marker_tracker.correspondence import ReferenceMatcher, rotation_matrix  # noqa: E402
from marker_tracker.detection import MarkerDetector  # noqa: E402
from marker_tracker.tracking import MarkerTracker, assign  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402
from sim_tactip.sim import NoiseModel, TacTipSim  # noqa: E402
from sim_tactip.skin import IMAGE_HEIGHT, IMAGE_WIDTH  # noqa: E402
from tqdm import tqdm  # noqa: E402

TIP_AXIS = np.array([IMAGE_WIDTH / 2.0, IMAGE_HEIGHT / 2.0])  # the sim camera's principal point
OWNER_RADIUS = 0.35  # spacings: a detection this close to a true centre belongs to that marker
GATE = 0.5  # spacings, the tracker's max_jump: the baseline's gate


def build_reference(sim: TacTipSim, detector: MarkerDetector) -> np.ndarray:
    """The tracker's reference from five rendered no-contact frames, as sim marker indices."""
    tracker = MarkerTracker(sim.n_markers, reference_frames=5)
    rest = sim.reference_positions()
    for _ in range(20):
        noisy = rest + sim.rng.normal(0.0, 0.8, rest.shape)
        tracker.update(detector.detect(sim.render(noisy)))
        if tracker.reference_ready:
            break
    else:
        raise RuntimeError('no reference from the rest frames')
    return tracker.reference


def taps(sim: TacTipSim, count: int, rng: np.random.Generator) -> np.ndarray:
    """(count, M, 2) marker positions of random taps (the skin model, one frame's noise)."""
    stimuli = rng.integers(1, 10, count)
    out = np.empty((count, sim.n_markers, 2))
    for stimulus in np.unique(stimuli):
        which = np.flatnonzero(stimuli == stimulus)
        depths = rng.uniform(1.0, 5.0, len(which))
        for j, depth in zip(which, depths, strict=True):
            displacement, _ = sim.tap_batch(
                int(stimulus), rng.uniform(-15, 15, 1), rng.uniform(-90, 90, 1), depth
            )
            out[j] = sim.reference_positions() + displacement.reshape(-1, 2)
    return out


def whole_skin_motion(positions, spacing, max_shift, max_rotation_deg, rng):
    """Shift uniform over a disc of ``max_shift`` spacings, rotation about the tip axis."""
    angle = np.deg2rad(rng.uniform(-max_rotation_deg, max_rotation_deg))
    radius = max_shift * spacing * np.sqrt(rng.uniform())
    direction = rng.uniform(0, 2 * np.pi)
    shift = radius * np.array([np.cos(direction), np.sin(direction)])
    return TIP_AXIS + (positions - TIP_AXIS) @ rotation_matrix(angle).T + shift


class Score:
    """Correct / wrong / lost counts of one method over all frames."""

    def __init__(self):
        self.correct = self.wrong = self.lost = self.detectable = self.refused = 0
        self.seconds = []
        self.cpu_seconds = []

    def timed(self, function, *args):
        """Call ``function``, recording its wall-clock and this process's CPU time."""
        wall, cpu = time.perf_counter(), time.process_time()
        result = function(*args)
        self.cpu_seconds.append(time.process_time() - cpu)
        self.seconds.append(time.perf_counter() - wall)
        return result

    def add(self, rows, cols, owner, marker_of, detectable):
        """``owner[j]``: sim marker of detection j (-1: none); ``marker_of[i]``: sim index of
        reference marker i; ``detectable``: (M,) sim markers with their own detection."""
        truth = marker_of[rows]
        right = owner[cols] == truth
        self.correct += int(right.sum())
        self.wrong += int((~right).sum())
        seen = np.zeros(len(marker_of), bool)
        seen[truth[right]] = True
        self.detectable += int(detectable.sum())
        self.lost += int((detectable & ~seen).sum())

    def figures(self) -> dict:
        ms = np.array(self.seconds) * 1e3
        cpu_ms = np.array(self.cpu_seconds) * 1e3
        return {
            'matched_correct_pct': round(100.0 * self.correct / max(self.detectable, 1), 4),
            'wrong_pairs': self.wrong,
            'lost': self.lost,
            'refused_frames': self.refused,
            'ms_median': round(float(np.median(ms)), 3),
            'ms_p99': round(float(np.percentile(ms, 99)), 3),
            'ms_mean': round(float(ms.mean()), 3),
            'cpu_ms_median': round(float(np.median(cpu_ms)), 3),
            'cpu_ms_mean': round(float(cpu_ms.mean()), 3),
        }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--frames', type=int, default=10000, help='frames (default 10000)')
    parser.add_argument('--seed', type=int, default=1)
    parser.add_argument('--max-shift', type=float, default=1.5, help='spacings (default 1.5)')
    parser.add_argument('--max-rotation', type=float, default=10.0, help='deg (default 10)')
    parser.add_argument('--quiet', action='store_true', help='no progress bar')
    args = parser.parse_args(argv)
    cpu = sorted(os.sched_getaffinity(0))[-1]
    os.sched_setaffinity(0, {cpu})
    cv2.setNumThreads(1)

    rng = np.random.default_rng(args.seed)
    sim = TacTipSim(seed=args.seed, noise=NoiseModel(marker_sigma_px=0.8, frames=1))
    detector = MarkerDetector()
    reference = build_reference(sim, detector)
    truth_reference = sim.reference_positions()
    marker_of = cKDTree(truth_reference).query(reference)[1]
    matcher = ReferenceMatcher(reference)
    spacing = matcher.lattice.spacing
    ours, baseline = Score(), Score()
    detect_seconds = []
    batch = 500
    with tqdm(total=args.frames, unit='frame', disable=args.quiet) as bar:
        for start in range(0, args.frames, batch):
            count = min(batch, args.frames - start)
            for positions in taps(sim, count, rng):
                true = whole_skin_motion(
                    positions, spacing, args.max_shift, args.max_rotation, rng
                )
                image = sim.render(true)
                tic = time.perf_counter()
                detections = detector.detect(image)
                detect_seconds.append(time.perf_counter() - tic)
                distance, nearest = cKDTree(true).query(detections)
                owner = np.where(distance < OWNER_RADIUS * spacing, nearest, -1)
                detectable = np.zeros(len(true), bool)
                detectable[owner[owner >= 0]] = True

                found = ours.timed(matcher.match, detections)
                ours.refused += bool(found.message)
                ours.add(found.rows, found.cols, owner, marker_of, detectable)

                rows, cols = baseline.timed(assign, reference, detections, GATE * spacing)
                baseline.add(rows, cols, owner, marker_of, detectable)
            bar.update(count)
    sim.close()

    result = {
        'frames': args.frames,
        'max_shift_spacings': args.max_shift,
        'max_rotation_deg': args.max_rotation,
        'spacing_px': round(spacing, 2),
        'correspondence': ours.figures(),
        'baseline_gated': baseline.figures(),
        'detect_ms_median': round(float(np.median(detect_seconds)) * 1e3, 3),
    }
    c, b = result['correspondence'], result['baseline_gated']
    result['ratio_matched_correct'] = round(
        c['matched_correct_pct'] / max(b['matched_correct_pct'], 1e-9), 3
    )
    result['ratio_ms_median'] = round(c['ms_median'] / max(b['ms_median'], 1e-9), 2)
    result['ratio_cpu_ms_median'] = round(c['cpu_ms_median'] / max(b['cpu_ms_median'], 1e-9), 2)
    result['load_average'] = [round(v, 2) for v in os.getloadavg()]
    result['goals_met'] = bool(
        c['matched_correct_pct'] >= 99.5 and c['wrong_pairs'] == 0 and c['cpu_ms_median'] <= 3.0
    )
    print(
        f'{args.frames} sim_tactip frames, shift <= {args.max_shift} spacings '
        f'({args.max_shift * spacing:.0f} px), rotation <= {args.max_rotation} deg, '
        f'spacing {spacing:.1f} px; one core'
    )
    print(
        f'{"method":<26}{"matched ok %":>13}{"wrong":>8}{"lost":>8}{"cpu ms":>8}'
        f'{"wall ms":>9}{"wall p99":>9}'
    )
    for name, fig in (('correspondence', c), ('baseline: gated 0.5 sp', b)):
        print(
            f'{name:<26}{fig["matched_correct_pct"]:>13.3f}{fig["wrong_pairs"]:>8}'
            f'{fig["lost"]:>8}{fig["cpu_ms_median"]:>8.2f}{fig["ms_median"]:>9.2f}'
            f'{fig["ms_p99"]:>9.2f}'
        )
    print(
        f'refused frames: {c["refused_frames"]}; detection {result["detect_ms_median"]:.2f} ms '
        f'median; ratio correspondence / baseline: matched {result["ratio_matched_correct"]}x, '
        f'CPU time {result["ratio_cpu_ms_median"]}x; load average {result["load_average"]}'
    )
    print(
        '(medians per frame; cpu = this process\'s CPU time, which other processes on a shared '
        'machine do not inflate; wall = elapsed)'
    )
    print(
        f'goals (>= 99.5 % matched correctly, 0 wrong pairs, <= 3 ms CPU per frame): '
        f'{"met" if result["goals_met"] else "NOT met"}'
    )
    print(json.dumps(result))
    return 0


if __name__ == '__main__':
    sys.exit(main())

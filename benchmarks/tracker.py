#!/usr/bin/env python3
"""Benchmark of marker_tracker: accuracy, identity keeping, occlusion, speed, node latency.

Frames come from sim_tactip's renderer (TacTipSim) with its ground-truth marker
positions: a sequence of random taps (stimulus 1-9, position +-15 mm across the
ridge, orientation +-90 deg, depth ramp to 4 mm and back), per-frame marker
noise (0.4 px), random extra blur, extra pixel noise and a +-20 % brightness
drift. ``--renderer synthetic`` uses marker_tracker.synthetic instead (a
Gaussian press field on a dome lattice) where sim_tactip is not available.

Figures:
- accuracy: mean / p99 centroid error of tracked markers (px), identity swaps
  (a tracked marker nearer another marker's true position than its own);
- occlusion: up to 10 markers hidden for 2-5 frames at a time; swaps among the
  others, hidden markers falsely reported as tracked, re-acquisition on the
  first frame back;
- speed on one core (this process pinned to one CPU, OpenCV single-threaded):
  detection + tracking frames/s (default detector, and at full resolution),
  and the same for cv2.SimpleBlobDetector + the same tracker on the same
  frames, as a ratio;
- node: tracker_node as its own process, frames published at 30 Hz, median
  frame-stamp-to-MarkerFrame-received latency (needs the built workspace; the
  probe runs under tactile_ws/env.sh in a child process, ROS_DOMAIN_ID 29).

Run: .venv/bin/python benchmarks/tracker.py [--frames 10000]. Last line: JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

from processes import stop_gently

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), '..'))
for _pkg in ('marker_tracker', 'sim_tactip', 'tactile_common'):
    sys.path.insert(0, os.path.join(ROOT, 'src', _pkg))

import cv2  # noqa: E402
import numpy as np  # noqa: E402
from marker_tracker.detection import DetectorConfig, MarkerDetector  # noqa: E402
from marker_tracker.synthetic import dome_positions, render  # noqa: E402
from marker_tracker.tracking import MarkerTracker  # noqa: E402
from scipy.optimize import linear_sum_assignment  # noqa: E402
from tqdm import tqdm  # noqa: E402

CREST_Z = 0.010  # m, crest height of every stimulus (shared scene contract)
STIMULUS_PITCH = 0.050  # m, stimulus k's crest at x = (k - 5) * pitch
TAP_DEPTHS_MM = (0.8, 1.6, 2.4, 3.2, 4.0)
DWELL_FRAMES = 5
FREE_FRAMES = 2
MARKER_NOISE_PX = 0.4
LATENCY_DOMAIN = 29


class SimSource:
    """Ground-truth marker positions per tap depth from TacTipSim (noise-free; noise added
    here)."""

    name = 'sim_tactip.TacTipSim'

    def __init__(self, seed):
        from sim_tactip.sim import NoiseModel, TacTipSim

        self.sim = TacTipSim(seed=seed, noise=NoiseModel.none())
        self.reference = self.sim.reference_positions()

    def positions(self, stimulus, position_mm, orientation_deg, depth_mm):
        x = (stimulus - 5) * STIMULUS_PITCH + position_mm * 1e-3
        self.sim.set_pose(x, 0.0, CREST_Z - depth_mm * 1e-3, np.deg2rad(orientation_deg))
        return self.sim.marker_positions()

    def render(self, positions):
        return self.sim.render(positions)


class SyntheticSource:
    """Stand-in when sim_tactip is missing: a radial press field on a dome lattice."""

    name = 'marker_tracker.synthetic'

    def __init__(self, seed):
        self.reference = dome_positions(127, (320.0, 240.0), spacing=30.0, dome_radius=205.0)
        self.rng = np.random.default_rng(seed)

    def positions(self, stimulus, position_mm, orientation_deg, depth_mm):
        centre = self.reference[0] + np.array([position_mm * 8.0, 0.0])
        offset = self.reference - centre
        distance = np.hypot(*offset.T)
        push = depth_mm * 3.0 * np.exp(-(distance**2) / (2 * (30.0 + 10 * stimulus) ** 2))
        return self.reference + push[:, None] * offset / np.maximum(distance, 1.0)[:, None]

    def render(self, positions):
        return render(
            positions,
            radius=4.5,
            amplitude=170.0,
            background=35.0,
            blur_sigma=1.1,
            noise_sigma=3.0,
            rng=self.rng,
        )


def tap_sequence(source, n_frames, rng):
    """Yield true marker positions, frame by frame: no-contact frames, then random taps."""
    yield from (source.reference.copy() for _ in range(8))
    produced = 8
    while produced < n_frames:
        stimulus = int(rng.integers(1, 10))
        position = float(rng.uniform(-15.0, 15.0))
        orientation = float(rng.uniform(-90.0, 90.0))
        ramp = [source.positions(stimulus, position, orientation, d) for d in TAP_DEPTHS_MM]
        frames = [source.reference] * FREE_FRAMES + ramp + [ramp[-1]] * DWELL_FRAMES + ramp[::-1]
        for clean in frames:
            if produced >= n_frames:
                return
            produced += 1
            yield clean


def degrade(image, index, rng):
    """Extra blur, pixel noise and a slow +-20 % brightness drift."""
    gain = 1.0 + 0.2 * np.sin(2 * np.pi * index / 997.0)
    sigma = rng.uniform(0.0, 1.0)
    out = image.astype(np.float32)
    if sigma > 0.2:
        out = cv2.GaussianBlur(out, (0, 0), sigma)
    out = out * gain + rng.normal(0.0, 2.0, out.shape).astype(np.float32)
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)


def frames(source, n_frames, seed, occlusion=False):
    """Yield (image, true positions, visibility mask) for each frame of the sequence."""
    rng = np.random.default_rng(seed)
    hidden_until = np.zeros(len(source.reference), int)
    for index, clean in enumerate(tap_sequence(source, n_frames, rng)):
        truth = clean + rng.normal(0.0, MARKER_NOISE_PX, clean.shape)
        shown = np.ones(len(truth), bool)
        if occlusion and index >= 8:
            if index % 25 == 0:
                chosen = rng.choice(len(truth), int(rng.integers(1, 11)), replace=False)
                hidden_until[chosen] = index + int(rng.integers(2, 6))
            shown = hidden_until <= index
        drawn = np.where(shown[:, None], truth, -1000.0)  # off-image: not drawn
        yield degrade(source.render(drawn), index, rng), truth, shown


def blob_detector():
    params = cv2.SimpleBlobDetector_Params()
    params.filterByColor, params.blobColor = True, 255
    params.filterByArea, params.minArea, params.maxArea = True, 6, 1500
    params.filterByCircularity = params.filterByInertia = params.filterByConvexity = False
    return cv2.SimpleBlobDetector_create(params)


def run_tracker(sequence, n_frames, detect, n_markers, desc, keep_images=0):
    """Detect + track every frame of ``sequence`` (image, truth, visible).

    Returns a dict of positions, tracked, truths, visible, seconds per frame,
    the tracker's reference, and the first ``keep_images`` images.
    """
    tracker = MarkerTracker(n_markers, reference_frames=5)
    out = {
        'positions': np.full((n_frames, n_markers, 2), np.nan),
        'tracked': np.zeros((n_frames, n_markers), bool),
        'truths': np.zeros((n_frames, n_markers, 2)),
        'visible': np.ones((n_frames, n_markers), bool),
        'seconds': np.zeros(n_frames),
        'images': [],
    }
    for i, (image, truth, shown) in enumerate(
        tqdm(sequence, total=n_frames, desc=desc, leave=False, file=sys.stderr)
    ):
        start = time.perf_counter()
        result = tracker.update(detect(image))
        out['seconds'][i] = time.perf_counter() - start
        if result.positions is not None:
            out['positions'][i], out['tracked'][i] = result.positions, result.tracked
        out['truths'][i], out['visible'][i] = truth, shown
        if i < keep_images:
            out['images'].append(image)
    out['reference'] = tracker.reference
    return out


def throughput(images, detect, n_markers, repeats=3):
    """Frames/s of detect + track over ``images`` in a tight loop (best of ``repeats``: the
    machine is shared, and the best pass is the one least disturbed by other processes)."""
    best = np.inf
    for _ in range(repeats):
        tracker = MarkerTracker(n_markers, reference_frames=5)
        start = time.perf_counter()
        for image in images:
            tracker.update(detect(image))
        best = min(best, time.perf_counter() - start)
    return len(images) / best


def identity_map(reference, truth_reference):
    """Tracker index -> ground-truth index, by matching the two references."""
    if reference is None:
        return None
    d = np.hypot(*(reference[:, None, :] - truth_reference[None, :, :]).transpose(2, 0, 1))
    rows, cols = linear_sum_assignment(d)
    mapping = np.empty(len(reference), int)
    mapping[rows] = cols
    return mapping


def score(positions, tracked, truths, visible, mapping, start):
    """Centroid errors, identity swaps and false tracks from frame ``start`` on."""
    errors, swaps, swap_frames, false_tracks = [], 0, 0, 0
    for i in range(start, len(truths)):
        ok = tracked[i]
        truth = truths[i][mapping]
        shown = visible[i][mapping]
        false_tracks += int((ok & ~shown).sum())
        ok = ok & shown
        d = np.hypot(*(positions[i][:, None, :] - truths[i][None, :, :]).transpose(2, 0, 1))
        d[:, ~visible[i]] = np.inf
        nearest = np.argmin(d, axis=1)
        wrong = ok & (nearest != mapping)
        swaps += int(wrong.sum())
        swap_frames += int(wrong.any())
        errors.append(np.hypot(*(positions[i][ok] - truth[ok]).T))
    errors = np.concatenate(errors) if errors else np.zeros(0)
    return {
        'mean_error_px': float(errors.mean()) if errors.size else float('nan'),
        'p99_error_px': float(np.percentile(errors, 99)) if errors.size else float('nan'),
        'identity_swaps': swaps,
        'frames_with_swaps': swap_frames,
        'false_tracks': false_tracks,
        'tracked_fraction': float(tracked[start:].mean()),
    }


def reacquisition(tracked, visible, mapping):
    """Of the markers that reappear after hiding, the fraction tracked on the first frame back."""
    shown = visible[:, mapping]
    back = shown[1:] & ~shown[:-1]
    total = int(back.sum())
    first = int((back & tracked[1:]).sum())
    return total, first


def node_latency(frames, n_frames, timeout_s):
    """Run the latency probe under tactile_ws/env.sh; its JSON result, or the reason it could not
    run."""
    env_sh = os.path.join(ROOT, 'tactile_ws', 'env.sh')
    if not os.path.exists(os.path.join(ROOT, 'install', 'setup.bash')):
        return {'skipped': 'workspace not built (run tactile_ws/setup.sh)'}
    path = os.path.join(ROOT, 'benchmarks', '.tracker_latency_frames.npy')
    np.save(path, np.array(frames))
    command = (
        f'source {env_sh} && export ROS_DOMAIN_ID={LATENCY_DOMAIN} && '
        f'exec python {os.path.abspath(__file__)} --latency-probe {path} --latency-frames '
        f'{n_frames}'
    )
    try:
        result = subprocess.run(
            ['bash', '-c', command], capture_output=True, text=True, timeout=timeout_s
        )
    except subprocess.TimeoutExpired:
        return {'skipped': f'latency probe did not finish within {timeout_s} s'}
    finally:
        os.remove(path)
    lines = result.stdout.strip().splitlines()
    if result.returncode != 0 or not lines:
        return {
            'skipped': f'latency probe failed (exit {result.returncode}): '
            f'{result.stderr.strip()[-400:]}'
        }
    return json.loads(lines[-1])


def latency_probe(frames_path, n_frames):
    """Child process: start tracker_node, publish frames at 30 Hz, time MarkerFrame arrivals."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticStatus
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Image
    from tactile_common.image_conversion import numpy_to_image
    from tactile_common.qos import SENSOR_QOS, STATUS_QOS

    from tactile_common import topics
    from tactile_msgs.msg import MarkerFrame

    frames = np.load(frames_path)
    node_proc = subprocess.Popen(
        [sys.executable, '-m', 'marker_tracker.tracker_node'],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    rclpy.init()
    node = rclpy.create_node('tracker_latency_probe')
    latencies = []

    def on_frame(msg):
        now = node.get_clock().now().nanoseconds
        latencies.append((now - (msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)) / 1e6)

    node.create_subscription(MarkerFrame, topics.DISPLACEMENT, on_frame, SENSOR_QOS)
    status = {}
    node.create_subscription(
        DiagnosticStatus,
        '/marker_tracker/status',
        lambda msg: status.update({kv.key: kv.value for kv in msg.values}),
        STATUS_QOS,
    )
    publisher = node.create_publisher(Image, topics.IMAGE_RAW, SENSOR_QOS)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 30.0
        while (
            publisher.get_subscription_count() == 0
            or node.count_publishers(topics.DISPLACEMENT) == 0
        ):
            if time.monotonic() > deadline or node_proc.poll() is not None:
                raise RuntimeError('tracker_node did not come up')
            executor.spin_once(timeout_sec=0.05)
        warmup = 10
        next_time = time.monotonic()
        for i in range(n_frames + warmup):
            if i == warmup:
                latencies.clear()
            msg = numpy_to_image(
                frames[i % len(frames)], 'mono8', node.get_clock().now().to_msg(), 'camera'
            )
            publisher.publish(msg)
            next_time += 1.0 / 30.0
            while time.monotonic() < next_time:
                executor.spin_once(timeout_sec=max(0.0, next_time - time.monotonic()))
        end = time.monotonic() + 1.5  # the node's next ~/status carries its own processing time
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        stop_gently(node_proc)
    lat = np.array(latencies)
    print(
        json.dumps(
            {
                'frames_sent': n_frames,
                'frames_received': int(lat.size),
                'median_ms': float(np.median(lat)) if lat.size else float('nan'),
                'p90_ms': float(np.percentile(lat, 90)) if lat.size else float('nan'),
                'node_detect_track_ms_median': float(status.get('detect_track_ms_median', 'nan')),
            }
        )
    )


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument(
        '--frames', type=int, default=10000, help='frames in the accuracy sequence'
    )
    parser.add_argument(
        '--baseline-frames',
        type=int,
        default=1000,
        help='first frames of that sequence also run through SimpleBlobDetector',
    )
    parser.add_argument(
        '--occlusion-frames', type=int, default=1500, help='frames in the occlusion sequence'
    )
    parser.add_argument(
        '--latency-frames', type=int, default=300, help='frames sent to the node (0 = skip)'
    )
    parser.add_argument('--renderer', choices=('sim', 'synthetic'), default='sim')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--latency-probe', help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.latency_probe:
        return latency_probe(args.latency_probe, args.latency_frames)

    cpu = sorted(os.sched_getaffinity(0))[-1]
    os.sched_setaffinity(0, {cpu})
    cv2.setNumThreads(1)
    source = SimSource(args.seed) if args.renderer == 'sim' else SyntheticSource(args.seed)
    n = len(source.reference)
    print(f'renderer: {source.name}, {n} markers, one core (cpu {cpu}), OpenCV {cv2.__version__}')

    detector = MarkerDetector()
    nb = min(args.baseline_frames, args.frames)
    run = run_tracker(
        frames(source, args.frames, args.seed),
        args.frames,
        detector.detect,
        n,
        'rendering + tracking',
        keep_images=max(nb, 60),
    )
    seconds = run['seconds']
    mapping = identity_map(run['reference'], source.reference)
    ours = score(run['positions'], run['tracked'], run['truths'], run['visible'], mapping, start=5)
    ours['ms_median'] = float(np.median(seconds[5:]) * 1e3)
    ours['order_matches_sim'] = bool(np.array_equal(mapping, np.arange(n)))

    blobs = blob_detector()

    def blob_detect(image):
        return np.array([k.pt for k in blobs.detect(image)]).reshape(-1, 2)

    replay = zip(run['images'][:nb], run['truths'][:nb], run['visible'][:nb], strict=True)
    base = run_tracker(replay, nb, blob_detect, n, 'SimpleBlobDetector')
    b_map = identity_map(base['reference'], source.reference)
    baseline = (
        score(base['positions'], base['tracked'], base['truths'], base['visible'], b_map, start=5)
        if b_map is not None
        else {'mean_error_px': float('nan'), 'identity_swaps': -1, 'tracked_fraction': 0.0}
    )
    baseline['ms_median'] = float(np.median(base['seconds'][5:]) * 1e3)
    timed = run['images'][:nb]
    ours['fps'] = throughput(timed, detector.detect, n)
    baseline['fps'] = throughput(timed, blob_detect, n)
    full_detector = MarkerDetector(DetectorConfig(downscale=1))
    replay = zip(run['images'][:nb], run['truths'][:nb], run['visible'][:nb], strict=True)
    full_run = run_tracker(replay, nb, full_detector.detect, n, 'full resolution')
    full = score(
        full_run['positions'],
        full_run['tracked'],
        full_run['truths'],
        full_run['visible'],
        identity_map(full_run['reference'], source.reference),
        start=5,
    )
    full['fps'] = throughput(timed, full_detector.detect, n)

    occ = run_tracker(
        frames(source, args.occlusion_frames, args.seed + 1, occlusion=True),
        args.occlusion_frames,
        detector.detect,
        n,
        'occlusion',
    )
    o_map = identity_map(occ['reference'], source.reference)
    occlusion = score(
        occ['positions'], occ['tracked'], occ['truths'], occ['visible'], o_map, start=5
    )
    back, first = reacquisition(occ['tracked'], occ['visible'], o_map)
    occlusion.update(
        {
            'reappearances': back,
            'reacquired_first_frame': first,
            'max_hidden_at_once': int((~occ['visible']).sum(axis=1).max()),
        }
    )

    latency = (
        node_latency(run['images'][:60], args.latency_frames, timeout_s=120)
        if args.latency_frames
        else {'skipped': '--latency-frames 0'}
    )

    print(
        f'\naccuracy over {args.frames} frames of random taps (noise, blur, +-20 % brightness '
        'drift):'
    )
    print(
        f'  mean centroid error {ours["mean_error_px"]:.3f} px (p99 {ours["p99_error_px"]:.3f} '
        'px; goal < 0.3)'
    )
    print(
        f'  identity swaps {ours["identity_swaps"]} (goal 0); markers tracked '
        f'{100 * ours["tracked_fraction"]:.2f} %'
    )
    print(
        f'  canonical order equals the marker order of {source.name}: {ours["order_matches_sim"]}'
    )
    print(
        f'occlusion ({args.occlusion_frames} frames, up to {occlusion["max_hidden_at_once"]} '
        'markers hidden 2-5 frames):'
    )
    print(
        f'  swaps among the others {occlusion["identity_swaps"]}, hidden markers reported tracked '
        f'{occlusion["false_tracks"]}, re-acquired on the first frame back {first}/{back}'
    )
    print('speed, one core, detection + tracking, 640x480:')
    print(
        f'  (throughput: the first {nb} frames in a tight loop, best of 3; per-frame median '
        'within the '
        f'{args.frames}-frame run: {ours["ms_median"]:.2f} ms)'
    )
    print(
        f'  ours {ours["fps"]:.0f} frames/s (goal >= 300; default downscale '
        f'{detector.config.downscale})'
    )
    print(
        f'  ours at full resolution (downscale 1): {full["fps"]:.0f} frames/s, mean error '
        f'{full["mean_error_px"]:.3f} px, swaps {full["identity_swaps"]}'
    )
    print(
        f'  SimpleBlobDetector + same tracker: {baseline["fps"]:.0f} frames/s '
        f'({baseline["ms_median"]:.2f} ms median), mean error {baseline["mean_error_px"]:.3f} px, '
        f'swaps {baseline["identity_swaps"]}'
    )
    print(f'  speed ratio ours / SimpleBlobDetector: {ours["fps"] / baseline["fps"]:.1f}x')
    if 'skipped' in latency:
        print(f'node latency: skipped ({latency["skipped"]})')
    else:
        print(
            'node end-to-end latency (image stamp -> MarkerFrame received, 30 Hz, separate '
            'process): '
            f'median {latency["median_ms"]:.2f} ms, p90 {latency["p90_ms"]:.2f} ms '
            f'({latency["frames_received"]}/{latency["frames_sent"]} frames; goal < 5 ms median); '
            'of which conversion + detection + tracking in the node: '
            f'{latency["node_detect_track_ms_median"]:.2f} ms'
        )
    summary = {
        'renderer': source.name,
        'frames': args.frames,
        'accuracy': ours,
        'occlusion': occlusion,
        'full_resolution': full,
        'baseline_simple_blob': baseline,
        'speed_ratio': ours['fps'] / baseline['fps'],
        'node_latency': latency,
    }
    print(json.dumps(summary))
    return 0


if __name__ == '__main__':
    sys.exit(main())

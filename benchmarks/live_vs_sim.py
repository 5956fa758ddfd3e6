"""Does the live graph see what the ROS-free loop assumes? Each live tap against the simulator.

    .venv/bin/python benchmarks/live_vs_sim.py [--episodes 6] [--models models]

``benchmarks/policies.py`` measures the policies on the simulator's marker-space fast
path (``TacTipSim.tap_batch``), without images. This brings up the simulated graph
(``tactile_ws/up.sh --sim``: sim camera rendering, tracker detecting and averaging,
bridge, predictor, decision node), runs episodes with the ``episodes`` CLI, and
compares every ``TapObservation`` on ``/tactip/tap`` with the fast path at the
observation's own ``sensor_pose``: RMS difference of the 254 displacements (px), and of
the models' modes (position mm, orientation deg wrap-aware). Baseline, side by side: a
noisy fast-path tap against the noise-free one at the same poses, i.e. the marker noise
the simulator adds (frame averaging included); the ratio says how much detection and
tracking add. The modes of ambiguous taps jump between a mixture's peaks with any
noise, so the modes' baseline is the same comparison for the noisy fast-path tap.
Prints readable figures, then one JSON line.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from policies import simulated_graph
from processes import ROOT, under_env_sh


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--episodes', type=int, default=6)
    parser.add_argument('--models', default=str(ROOT / 'models'))
    args = parser.parse_args(argv)
    under_env_sh(__file__)

    import rclpy
    from mdn_perception.mixture import difference
    from sequential_decision.ambiguity_cli import load_models
    from sim_tactip.fast_path import FastPathReference, rms_px, within_profile
    from tactile_common.conversions import yaw_of
    from tactile_common.plate import Plate
    from tactile_common.qos import EVENT_QOS

    from tactile_msgs.msg import TapObservation

    models_dir = Path(args.models).resolve()
    models = load_models(models_dir)
    plate = Plate.load()
    reference = FastPathReference()
    observations = []
    with simulated_graph(models_dir):
        rclpy.init()
        node = rclpy.create_node('live_vs_sim')
        node.create_subscription(TapObservation, '/tactip/tap', observations.append, EVENT_QOS)
        episodes = subprocess.Popen(
            ['ros2', 'run', 'sequential_decision', 'episodes', '--count', str(args.episodes)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        while episodes.poll() is None:
            rclpy.spin_once(node, timeout_sec=0.1)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.1)
        node.destroy_node()
        rclpy.try_shutdown()

    rows = []
    for msg in observations:
        pose = msg.sensor_pose.position
        yaw = yaw_of(msg.sensor_pose.orientation)
        label = plate.label(pose.x, yaw)
        depth_mm = (plate.surface_z - pose.z) * 1e3
        if not within_profile(label.position_mm, depth_mm):
            continue
        truth, noisy_tap = (
            taps[0]
            for taps in reference.taps(
                label.stimulus, label.position_mm, label.orientation_deg, depth_mm
            )
        )
        live = np.asarray(msg.displacement, dtype=np.float32)
        row = {'live_px': rms_px(live, truth), 'baseline_px': rms_px(noisy_tap, truth)}
        for quantity, model in models.items():
            live_mode, clean_mode, noisy_mode = (
                model.predict(x[None, :]).mode()[0] for x in (live, truth, noisy_tap)
            )
            period = 180.0 if quantity == 'orientation' else None
            row[quantity] = float(difference(live_mode, clean_mode, period))
            row[f'{quantity}_baseline'] = float(difference(noisy_mode, clean_mode, period))
        rows.append(row)
    reference.close()
    if not rows:
        print(f'live_vs_sim: no usable observation of {len(observations)}', file=sys.stderr)
        return 1

    def rms(key):
        return round(math.sqrt(float(np.mean([r[key] ** 2 for r in rows]))), 3)

    figures = {
        'taps': len(rows),
        'observations': len(observations),
        'displacement_rms_px_live_vs_fast_path': rms('live_px'),
        'displacement_rms_px_baseline_marker_noise': rms('baseline_px'),
        'live_over_baseline': round(rms('live_px') / rms('baseline_px'), 2),
        'mode_rms_live_vs_fast_path': {q: rms(q) for q in models},
        'mode_rms_baseline_marker_noise': {q: rms(f'{q}_baseline') for q in models},
    }
    print(
        f"{figures['taps']} live taps (of {len(observations)} observations) against the fast path"
    )
    live, baseline = rms('live_px'), rms('baseline_px')
    print(
        f'  displacements: {live} px RMS; baseline (the simulator\'s own marker noise) '
        f"{baseline} px; ratio {figures['live_over_baseline']}"
    )
    units = {'position': 'mm', 'orientation': 'deg', 'curvature': 'LROC'}
    for label, key in (
        ('model modes, live vs fast path (RMS)', 'mode_rms_live_vs_fast_path'),
        ('  baseline, noisy vs clean fast path', 'mode_rms_baseline_marker_noise'),
    ):
        values = ', '.join(f'{q} {v} {units[q]}' for q, v in figures[key].items())
        print(f'  {label}: {values}')
    print(json.dumps(figures))
    return 0


if __name__ == '__main__':
    sys.exit(main())

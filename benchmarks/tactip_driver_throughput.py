"""How fast the driver's per-frame work runs on this machine, against the 30 frames/s a TacTip
camera gives.

Measures, for 640x480 frames of the simulated TacTip (sim_tactip renders):
decode of an MJPG video + conversion to mono8 (the camera node's file path),
numpy -> sensor_msgs/Image + CDR serialisation, and MCAP writing with each
compression (the recorder's path), plus MCAP replay decoding. Prints a table
and, as the last line, one JSON object.
Run: .venv/bin/python benchmarks/tactip_driver_throughput.py
"""

import json
import os
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
for package in ('tactip_driver', 'tactile_common', 'sim_tactip'):
    sys.path.insert(0, os.path.join(ROOT, 'src', package))
# Message definitions come from the ament index; the venv holds sensor_msgs' share/ even without
# env.sh.
os.environ.setdefault('AMENT_PREFIX_PATH', sys.prefix)

import cv2  # noqa: E402
import numpy as np  # noqa: E402
from sim_tactip.sim import TacTipSim  # noqa: E402
from tactip_driver.capture import to_output  # noqa: E402
from tactip_driver.mcap_io import McapRecorder, McapRecording  # noqa: E402

N_FRAMES = 150
CAMERA_FPS = 30.0


def sim_frames(n):
    sim = TacTipSim(seed=0)
    frames = []
    for i in range(n):
        depth = 0.004 * (0.5 - 0.5 * np.cos(2 * np.pi * i / 30))
        sim.set_pose(0.002, 0.0, 0.0105 - depth, 0.2)
        frames.append(sim.render())
    return frames


def per_frame_ms(function, items):
    started = time.perf_counter()
    for item in items:
        function(item)
    return (time.perf_counter() - started) / len(items) * 1e3


def main():
    frames = sim_frames(N_FRAMES)
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        video = os.path.join(tmp, 'sim.avi')
        writer = cv2.VideoWriter(video, cv2.VideoWriter_fourcc(*'MJPG'), CAMERA_FPS, (640, 480))
        for frame in frames:
            writer.write(cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR))
        writer.release()
        capture = cv2.VideoCapture(video, cv2.CAP_FFMPEG)
        started = time.perf_counter()
        count = 0
        while True:
            ok, pixels = capture.read()
            if not ok:
                break
            to_output(pixels, 'bgr8', 'mono8')
            count += 1
        results['video_decode_to_mono8_ms'] = (time.perf_counter() - started) / count * 1e3

        try:
            from rclpy.serialization import serialize_message
            from tactile_common.image_conversion import numpy_to_image
        except ImportError:
            serialize_message = None
        if serialize_message is not None:
            results['image_msg_and_cdr_ms'] = per_frame_ms(
                lambda f: serialize_message(numpy_to_image(f, 'mono8')), frames
            )
            payloads = [serialize_message(numpy_to_image(f, 'mono8')) for f in frames]
        else:
            # without ROS on the path: the CDR payload is header + raw pixels, the same copy
            payloads = [b'\x00' * 64 + f.tobytes() for f in frames]
        for compression in ('none', 'lz4', 'zstd'):
            path = os.path.join(tmp, f'run_{compression}.mcap')
            recorder = McapRecorder(path, compression=compression)
            recorder.add_topic('/tactip/image_raw', 'sensor_msgs/msg/Image')
            started = time.perf_counter()
            for i, payload in enumerate(payloads):
                recorder.write('/tactip/image_raw', payload, 1_000_000_000 + i * 33_333_333)
                if i % 30 == 29:
                    recorder.flush()  # the recorder's once-a-second flush at 30 frames/s
            recorder.close()
            results[f'record_{compression}_ms'] = (
                (time.perf_counter() - started) / len(payloads) * 1e3
            )
            results[f'record_{compression}_MB_per_s_of_video'] = (
                os.path.getsize(path) / 1e6 / (N_FRAMES / CAMERA_FPS)
            )
            if compression == 'zstd':
                started = time.perf_counter()
                count = sum(1 for _ in McapRecording(path).messages())
                results['replay_read_zstd_ms'] = (time.perf_counter() - started) / count * 1e3
    budget = 1e3 / CAMERA_FPS
    print(
        f'{N_FRAMES} simulated 640x480 TacTip frames; budget at {CAMERA_FPS:.0f} frames/s: '
        f'{budget:.1f} ms/frame'
    )
    print(f'{"step":40s} {"ms/frame":>9s} {"x budget":>9s}')
    for key, value in results.items():
        if key.endswith('_ms'):
            print(f'{key[:-3]:40s} {value:9.2f} {value / budget:9.3f}')
    for key, value in results.items():
        if key.endswith('MB_per_s_of_video'):
            print(f'{key:40s} {value:9.2f} MB/s on disk')
    results['budget_ms'] = budget
    print(json.dumps({key: round(value, 3) for key, value in results.items()}))


if __name__ == '__main__':
    main()

"""view_recording: a graph recording (tactip_driver record's MCAP) as the live view's channels.

``ros2 run tactile_tools view_recording run.mcap -o run.view.mcap`` decodes every recorded
message with the file's own schemas, passes it through the same ``LiveView`` as the live node
and writes the live view's channels, at the recorded log times, to a Foxglove MCAP file that
opens with ``tactile_ws/foxglove/layout.json``. The scene is sampled every ``--scene-period``
seconds and the health board every second of recorded time, and both once more at the end.
Topics the view does not show are skipped and counted; a message it cannot show is counted by
reason. ROS-free (no rclpy).
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter

import foxglove
from tactip_driver.mcap_io import McapIoError, McapRecording, decode
from tqdm import tqdm

from tactile_common import topics

from . import live_view_core as core
from .plate_geometry import load_plate_geometry


def dispatcher(view: core.LiveView, namespace: str = '/'):
    """A function (topic, message, now_s) -> the view's outputs, or None for a topic it does not
    show. Recorded topic names are resolved ones: the graph's names in ``namespace``."""

    def name(relative: str) -> str:
        return topics.resolved(relative, namespace)

    handlers = {
        name(topics.IMAGE_RAW): lambda msg: view.image('/tactip/image_raw', msg),
        name(topics.DEBUG_IMAGE): lambda msg: view.image('/tactip/debug_image', msg),
        name(topics.DISPLACEMENT): lambda msg: view.markers(msg),
        name(topics.TAP_OBSERVATION): lambda msg: view.tap(msg),
        name(topics.PREDICTION): lambda msg: view.prediction(msg),
        name(topics.DECISION): lambda msg: view.decision(msg),
        name(topics.ROBOT_POSE): lambda msg: view.pose(msg),
    }

    def handle(topic: str, msg, now_s: float):
        if topic in handlers:
            return handlers[topic](msg)
        if topic.endswith('/status'):
            return view.status(topic, msg, now_s)
        return None

    return handle


def convert(
    source: str,
    output: str,
    view: core.LiveView,
    scene_period_s: float = 0.2,
    namespace: str = '/',
) -> dict:
    """Write ``source``'s messages as the live view's channels to ``output``; counts by outcome."""
    recording = McapRecording(source)
    context = foxglove.Context()
    channels = core.make_channels(context)
    writer = core.open_mcap_file(output, context)
    handle = dispatcher(view, namespace)
    counts = Counter()
    next_scene = next_health = last_ns = None
    try:
        for message in tqdm(recording.messages(), desc='messages', unit='msg', file=sys.stderr):
            now_s = message.log_time_ns * 1e-9
            last_ns = message.log_time_ns
            try:
                outputs = handle(message.topic, decode(message), now_s)
            except core.ViewInputError as error:
                counts[f'rejected.{error.reason}'] += 1
                continue
            if outputs is None:
                counts[f'skipped.{message.topic}'] += 1
                continue
            counts['shown'] += 1
            if next_scene is None:
                next_scene = next_health = now_s
            if now_s >= next_scene:
                outputs = outputs + view.scene()
                next_scene = now_s + scene_period_s
            if now_s >= next_health:
                outputs = outputs + view.health(now_s)
                next_health = now_s + 1.0
            for topic, payload in outputs:
                channels[topic].log(payload, log_time=message.log_time_ns)
                counts[f'written.{topic}'] += 1
        if last_ns is not None:  # the state at the end of the recording
            for topic, payload in view.scene() + view.health(last_ns * 1e-9):
                channels[topic].log(payload, log_time=last_ns)
                counts[f'written.{topic}'] += 1
    finally:
        core.finish_mcap_file(writer, output)
    if recording.truncated_at:
        counts['truncated'] = 1
    return dict(counts)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog='view_recording',
        description="A recording's messages as the live view's channels (Foxglove MCAP).",
    )
    parser.add_argument('recording', help='MCAP written by tactip_driver record (ROS 2 CDR)')
    parser.add_argument('-o', '--output', required=True, help='Foxglove MCAP file to write')
    parser.add_argument('--scene-period', type=float, default=0.2, help='seconds per scene')
    parser.add_argument('--scene-file', help='stimulus plate layout (default: sim_scene.yaml)')
    parser.add_argument(
        '--namespace', default='/', help="the recorded graph's namespace (e.g. /left)"
    )
    options = parser.parse_args(argv)
    if not options.scene_period > 0:
        parser.error('--scene-period must be > 0')
    try:
        view = core.LiveView(load_plate_geometry(options.scene_file))
        counts = convert(
            options.recording, options.output, view, options.scene_period, options.namespace
        )
    except (McapIoError, ValueError, OSError) as error:
        print(f'view_recording: {error}', file=sys.stderr)
        return 1
    written = {
        k[len('written.') :]: v for k, v in sorted(counts.items()) if k.startswith('written.')
    }
    print(f'wrote {options.output}: {sum(written.values())} messages')
    for topic, count in written.items():
        print(f'  {topic}: {count}')
    for key, count in sorted(counts.items()):
        if key.startswith(('skipped.', 'rejected.')):
            print(f'  {key}: {count}')
    if 'truncated' in counts:
        print('  the recording ends in a truncated chunk (recorder killed); read up to it')
    return 0


if __name__ == '__main__':
    sys.exit(main())

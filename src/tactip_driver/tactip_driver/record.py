"""record: write chosen topics of the graph to an MCAP file that ros2 bag and MCAP tools read.

``record -o RUN.mcap [TOPIC ...]`` subscribes (raw CDR, no decoding) to each
topic once a publisher appears, with the reliability its publishers offer,
and writes every message to ``RUN.mcap.partial``. The file is flushed to disk
every ``--flush-period`` seconds; Ctrl-C or SIGTERM writes the footer and
renames it to ``RUN.mcap``.
"""

from __future__ import annotations

import argparse
import sys
import time

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from rclpy.utilities import remove_ros_args
from tactile_common.interfaces import import_type
from tactile_common.node_support import spin_node, status_message
from tactile_common.qos import STATUS_QOS, matching_qos

from tactile_common import topics

from .mcap_io import COMPRESSION, McapIoError, McapRecorder

DEFAULT_TOPICS = (
    topics.IMAGE_RAW,
    topics.TAP_OBSERVATION,
    topics.PREDICTION,
    topics.DECISION,
    topics.ROBOT_TAP_EVENT,
    topics.ROBOT_POSE,
)


class Recorder(Node):
    """Subscribe to topics as they appear and write their messages to an McapRecorder."""

    def __init__(
        self,
        output: str,
        wanted,
        compression='zstd',
        overwrite=False,
        flush_period_s=1.0,
        discovery_period_s=0.1,
        **kwargs,
    ):
        super().__init__('recorder', **kwargs)
        if not flush_period_s > 0:
            raise ValueError(f'flush period must be > 0 s, got {flush_period_s}')
        self.wanted = [self.resolve_topic_name(topic) for topic in wanted]
        try:
            self.recorder = McapRecorder(output, compression=compression, overwrite=overwrite)
        except McapIoError as error:
            raise ValueError(str(error)) from error
        self._subs = {}
        self._skipped: dict[str, str] = {}
        self._status_pub = self.create_publisher(DiagnosticStatus, topics.STATUS, STATUS_QOS)
        self.create_timer(discovery_period_s, self._discover)
        self.create_timer(flush_period_s, self.recorder.flush)
        self.create_timer(1.0, self._publish_status)
        self.get_logger().info(f'recording {", ".join(self.wanted)} to {self.recorder.partial}')
        self._discover()

    def _discover(self) -> None:
        for topic in self.wanted:
            if topic in self._subs or topic in self._skipped:
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue
            types = {info.topic_type for info in publishers}
            if len(types) > 1:
                self._skip(topic, f'publishers disagree on its type ({", ".join(sorted(types))})')
                continue
            type_name = types.pop()
            try:
                cls = import_type(type_name)
                self.recorder.add_topic(topic, type_name)
            except (ImportError, AttributeError, ValueError, McapIoError) as error:
                self._skip(topic, f'type {type_name} unavailable here: {error}')
                continue
            self._subs[topic] = self.create_subscription(
                cls,
                topic,
                lambda data, info, topic=topic: self._write(topic, data, info),
                matching_qos(publishers, depth=100),
                raw=True,
            )
            self.get_logger().info(f'recording {topic} ({type_name})')

    def _skip(self, topic: str, reason: str) -> None:
        self._skipped[topic] = reason
        self.get_logger().error(f'not recording {topic}: {reason}')

    def _write(self, topic: str, data: bytes, info) -> None:
        received = info.get('received_timestamp') or time.time_ns()
        self.recorder.write(topic, data, received, info.get('source_timestamp') or received)

    def _publish_status(self) -> None:
        values = {f'messages.{topic}': count for topic, count in self.recorder.counts.items()}
        values.update(
            {
                f'waiting.{topic}': 'no publisher yet'
                for topic in self.wanted
                if topic not in self._subs and topic not in self._skipped
            }
        )
        values.update({f'skipped.{topic}': reason for topic, reason in self._skipped.items()})
        values['bytes'] = self.recorder.bytes_written
        values['file'] = self.recorder.partial
        level = 'warn' if self._skipped else 'ok'
        self._status_pub.publish(status_message(self.get_name(), level, 'recording', values))

    def destroy_node(self):
        if hasattr(self, 'recorder') and not self.recorder.closed:
            path = self.recorder.close()
            total = sum(self.recorder.counts.values())
            print(
                f'record: wrote {total} messages to {path}: '
                + ', '.join(f'{topic} {count}' for topic, count in self.recorder.counts.items()),
                file=sys.stderr,
                flush=True,
            )
        return super().destroy_node()


def parse_args(argv):
    parser = argparse.ArgumentParser(
        prog='record',
        description='Record topics of the TacTip graph to an MCAP file (ROS 2 cdr messages).',
        epilog='Ctrl-C or SIGTERM finishes the file and exits 0; 2 on bad arguments.',
    )
    parser.add_argument(
        'topics',
        nargs='*',
        default=list(DEFAULT_TOPICS),
        help=f'topics to record (default: {" ".join(DEFAULT_TOPICS)})',
    )
    parser.add_argument('-o', '--output', required=True, help='the .mcap file to write')
    parser.add_argument(
        '--compression',
        choices=sorted(COMPRESSION),
        default='zstd',
        help='chunk compression (default zstd)',
    )
    parser.add_argument(
        '--flush-period',
        type=float,
        default=1.0,
        help='seconds between flushes to disk: at most this much is lost if the recorder is '
        'killed outright (default 1)',
    )
    parser.add_argument('--overwrite', action='store_true', help='replace an existing output file')
    return parser.parse_args(argv)


def main(args=None):
    argv = sys.argv if args is None else args
    options = parse_args(remove_ros_args(argv)[1:])
    return spin_node(
        lambda: Recorder(
            options.output,
            options.topics,
            options.compression,
            options.overwrite,
            options.flush_period,
        ),
        argv,
    )


if __name__ == '__main__':
    raise SystemExit(main())

"""camera_node: the TacTip's camera (or a video, image folder or MCAP recording) on
/tactip/image_raw.

Thin ROS layer over ``sources`` and ``capture``: declares and validates the
parameters, opens the source (a clear error and exit code 2 if it cannot),
publishes each frame as sensor_msgs/Image with sensor-data QoS stamped at
capture time, and ~/status once a second.
"""

from __future__ import annotations

import math

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Image
from tactile_common.conversions import ns_to_stamp
from tactile_common.health import HealthCounters
from tactile_common.image_conversion import numpy_to_image
from tactile_common.interfaces import import_type
from tactile_common.node_support import spin_node, status_message
from tactile_common.parameter_table import (
    FromNode,
    declare_table,
    parameter,
    parameter_table,
    positive,
    rule,
)
from tactile_common.qos import EVENT_QOS, SENSOR_QOS, STATUS_QOS

from tactile_common import topics

from .capture import AT_END, OUTPUT_ENCODINGS, Capture, CaptureSettings
from .sources import McapSource, SourceError, open_source

REPLAY_STAMPS = ('recorded', 'now')
NAN = float('nan')


def _positive_or_nan(value) -> None:
    """> 0, or NaN to leave the camera's setting"""
    if not math.isnan(value) and value <= 0:
        raise ValueError(f'must be > 0 (or NaN to leave it), got {value}')


@parameter_table
class CameraParameters:
    """The camera node's parameters: only frame_id is live (reopening a camera would drop
    frames mid-run)."""

    source: str = parameter(
        '0',
        'camera index (0), /dev/video path, video file, image folder, or .mcap recording to '
        'replay',
    )
    width: int = parameter(
        640,
        'image width: requested from a camera (status shows what it gave, camera.width); '
        'frames of files are resized to it (INTER_AREA); 0 with height 0 keeps the source size',
        unit='px',
    )
    height: int = parameter(480, 'image height (see width)', unit='px')
    frame_rate: float = parameter(
        30.0,
        'frame rate requested from a camera, and the pace of an image folder (video files and '
        'recordings keep their own rate)',
        unit='frames/s',
        validate=positive,
    )
    exposure: float = parameter(
        NAN,
        "camera exposure in the driver's units (V4L2: exposure_time_absolute, 100 us); a "
        "number switches auto exposure off first; NaN leaves the camera's setting",
        validate=_positive_or_nan,
    )
    brightness: float = parameter(NAN, "camera brightness in the driver's units; NaN leaves it")
    contrast: float = parameter(NAN, "camera contrast in the driver's units; NaN leaves it")
    drop_frames: int = parameter(
        5,
        'frames discarded each time a camera opens or reopens, while exposure settles (files '
        'and recordings drop none)',
    )
    encoding: str = parameter(
        'mono8',
        'published encoding (every source is converted: BT.601 grey, mono16 keeps the high byte)',
        choices=OUTPUT_ENCODINGS,
    )
    frame_id: str = parameter(
        'tactip_camera', 'frame_id of the published images (from the next frame)', live=True
    )
    at_end: str = parameter(
        'stop',
        'when a file or recording ends: stop (the node stays up, status finished) or loop',
        choices=AT_END,
    )
    replay_rate: float = parameter(
        1.0,
        'speed of video files, image folders and recordings relative to their recorded rate',
    )
    replay_image_topic: str = parameter(
        FromNode(
            lambda node: node.resolve_topic_name(topics.IMAGE_RAW),
            f"this namespace's `{topics.IMAGE_RAW}` (`/{topics.IMAGE_RAW}` at the root)",
        ),
        'image topic read from a recording (default: this namespace\'s image topic)',
    )
    replay_topics: list[str] = parameter(
        FromNode(
            lambda node: [node.resolve_topic_name(topics.ROBOT_TAP_EVENT)],
            f"[this namespace's `{topics.ROBOT_TAP_EVENT}`] "
            f'(`[/{topics.ROBOT_TAP_EVENT}]` at the root)',
        ),
        'other topics of a recording republished at their recorded times, so the tracker sees '
        'the taps again; [\'\'] for none; topics absent from the file are warned about and '
        'skipped',
    )
    replay_stamps: str = parameter(
        'recorded',
        'stamps of replayed messages: recorded (as in the file, like ros2 bag play) or now '
        '(shifted to replay time)',
        choices=REPLAY_STAMPS,
    )
    retry_initial_s: float = parameter(
        0.5, 'first wait before reopening a failed camera', unit='s'
    )
    retry_max_s: float = parameter(
        5.0, 'longest wait between reopening attempts (the wait doubles each time)', unit='s'
    )
    stall_after_s: float = parameter(
        1.0,
        'a camera with no frame for this long is reported stalled (status ERROR) while its '
        'read is still blocked',
        unit='s',
    )
    status_period_s: float = parameter(
        1.0, 'period of ~/status', unit='s', value_range=(0.01, 3600.0)
    )

    def capture_settings(self) -> CaptureSettings:
        return CaptureSettings(
            encoding=self.encoding,
            width=self.width,
            height=self.height,
            drop_frames=self.drop_frames,
            at_end=self.at_end,
            rate=self.replay_rate,
            retry_initial_s=self.retry_initial_s,
            retry_max_s=self.retry_max_s,
            stall_after_s=self.stall_after_s,
        )

    @rule
    def capture(self) -> None:
        """width and height both > 0 or both 0, drop_frames >= 0, replay_rate > 0,
        0 < retry_initial_s <= retry_max_s, stall_after_s > 0 (CaptureSettings.validate)"""
        self.capture_settings().validate()


class CameraNode(Node):
    """Publish TacTip frames from a camera, video, image folder or recording."""

    def __init__(self, source=None, **kwargs):
        """``source``: an already open source object to use instead of the ``source`` parameter
        (tests)."""
        super().__init__('camera', **kwargs)
        self.params = p = declare_table(self, CameraParameters)
        self._replay_now = p.replay_stamps == 'now'
        self._health = HealthCounters()
        clock = lambda: self.get_clock().now().nanoseconds  # noqa: E731 - stamps from the node's clock
        if source is None:
            try:
                source = open_source(
                    p.source,
                    width=p.width,
                    height=p.height,
                    fps=p.frame_rate,
                    exposure=p.exposure,
                    brightness=p.brightness,
                    contrast=p.contrast,
                    image_topic=p.replay_image_topic,
                    passthrough_topics=[t for t in p.replay_topics if t],
                    clock=clock,
                )
            except SourceError as error:
                raise ValueError(str(error)) from error
        self._image_pub = self.create_publisher(Image, topics.IMAGE_RAW, SENSOR_QOS)
        self._status_pub = self.create_publisher(DiagnosticStatus, topics.STATUS, STATUS_QOS)
        self._passthrough = {}
        if isinstance(source, McapSource):
            self._open_passthrough(source)
        self.capture = Capture(
            source,
            p.capture_settings(),
            self._publish_frame,
            self._publish_passthrough,
            self._log_event,
            clock=clock,
        )
        self.create_timer(p.status_period_s, self._publish_status)
        self.get_logger().info(
            f'publishing {source.description} on {self._image_pub.topic_name} as {p.encoding}'
        )
        self.capture.start()

    def _open_passthrough(self, source: McapSource) -> None:
        if not source.complete:
            self.get_logger().warning(
                f'{source.path} has no footer (recorder interrupted): replaying it up to '
                f'its last complete chunk'
            )
        for topic in source.missing_topics:
            self.get_logger().warning(
                f'replay topic {topic} is not in {source.path}; not replayed'
            )
        for topic, type_name in list(source.topic_types.items()):
            try:
                cls = import_type(type_name)
            except (ImportError, AttributeError, ValueError) as error:
                self.get_logger().warning(
                    f'replay topic {topic}: type {type_name} is not installed here '
                    f'({error}); not replayed'
                )
                continue
            self._passthrough[topic] = (cls, self.create_publisher(cls, topic, EVENT_QOS))

    def _stamp(self, frame) -> int:
        if frame.recorded_stamp_ns is None:
            return frame.capture_ns
        if self._replay_now:
            return frame.recorded_stamp_ns + (frame.capture_ns - frame.media_ns)
        return frame.recorded_stamp_ns

    def _publish_frame(self, image, frame) -> None:
        msg = numpy_to_image(
            image, self.params.encoding, ns_to_stamp(self._stamp(frame)), self.params.frame_id
        )
        self._image_pub.publish(msg)

    def _publish_passthrough(self, item) -> None:
        if item.topic not in self._passthrough:
            return
        cls, publisher = self._passthrough[item.topic]
        if not self._replay_now or item.header_stamp_ns is None:
            publisher.publish(item.data)
            return
        msg = deserialize_message(item.data, cls)
        now = self.get_clock().now().nanoseconds
        msg.header.stamp = ns_to_stamp(item.header_stamp_ns + (now - item.media_ns))
        publisher.publish(msg)

    def _log_event(self, kind: str, text: str) -> None:
        logger = self.get_logger()
        if kind in ('error', 'bad_frame', 'publish_error'):
            if self._health.reject(kind):
                logger.warning(text + ('; retrying' if kind == 'error' else '; skipped'))
        elif kind in ('recovered', 'end', 'loop'):
            logger.info(text)

    def _publish_status(self) -> None:
        values = self.capture.status()
        state = values['state']
        level = {
            'running': 'ok',
            'finished': 'ok',
            'reconnecting': 'error',
            'stalled': 'error',
        }.get(state, 'warn')
        if level == 'ok' and values['bad_frames']:
            level = 'warn'
        message = (
            state if not values['last_error'] else f'{state}; last error: {values["last_error"]}'
        )
        actual = getattr(self.capture.source, 'actual', {})
        values.update({f'camera.{key}': value for key, value in actual.items()})
        self._status_pub.publish(status_message(self.get_name(), level, message, values))

    def destroy_node(self):
        if hasattr(self, 'capture'):
            self.capture.stop()
        return super().destroy_node()


def main(args=None):
    return spin_node(lambda: CameraNode(), args)


if __name__ == '__main__':
    raise SystemExit(main())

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
from tactile_common.node_support import declare, spin_node, status_message
from tactile_common.qos import EVENT_QOS, SENSOR_QOS, STATUS_QOS

from tactile_common import topics

from .capture import Capture, CaptureSettings
from .sources import McapSource, SourceError, open_source

REPLAY_STAMPS = ('recorded', 'now')
NAN = float('nan')


class CameraNode(Node):
    """Publish TacTip frames from a camera, video, image folder or recording."""

    def __init__(self, source=None, **kwargs):
        """``source``: an already open source object to use instead of the ``source`` parameter
        (tests)."""
        super().__init__('camera', **kwargs)
        p = {
            'source': declare(
                self,
                'source',
                '0',
                'camera index (0), /dev/video path, video file, image folder, '
                'or .mcap recording to replay',
            ),
            'width': declare(
                self,
                'width',
                640,
                'image width in px: requested from a camera, files are resized '
                'to it; 0 with height 0 keeps the source size',
            ),
            'height': declare(self, 'height', 480, 'image height in px (see width)'),
            'frame_rate': declare(
                self,
                'frame_rate',
                30.0,
                'frames/s requested from a camera, and the pace of '
                'an image folder (video files and recordings keep their own rate)',
            ),
            'exposure': declare(
                self,
                'exposure',
                NAN,
                'camera exposure in the driver\'s units (V4L2: '
                'exposure_time_absolute, 100 us); setting it switches auto exposure off; '
                'NaN leaves the camera\'s setting',
            ),
            'brightness': declare(
                self, 'brightness', NAN, 'camera brightness in the driver\'s units; NaN leaves it'
            ),
            'contrast': declare(
                self, 'contrast', NAN, 'camera contrast in the driver\'s units; NaN leaves it'
            ),
            'drop_frames': declare(
                self,
                'drop_frames',
                5,
                'frames discarded each time a camera opens or reopens, '
                'while exposure settles (files and recordings drop none)',
            ),
            'encoding': declare(
                self, 'encoding', 'mono8', 'published encoding', choices=('mono8', 'bgr8')
            ),
            'frame_id': declare(
                self,
                'frame_id',
                'tactip_camera',
                'frame_id of the published images',
                on_change=lambda value: setattr(self, '_frame_id', value),
            ),
            'at_end': declare(
                self, 'at_end', 'stop', 'when a file or recording ends', choices=('stop', 'loop')
            ),
            'replay_rate': declare(
                self,
                'replay_rate',
                1.0,
                'speed of video files, image folders and recordings '
                'relative to their recorded rate',
            ),
            'replay_image_topic': declare(
                self,
                'replay_image_topic',
                self.resolve_topic_name(topics.IMAGE_RAW),
                'image topic read from a recording (default: this namespace\'s image topic)',
            ),
            'replay_topics': declare(
                self,
                'replay_topics',
                [self.resolve_topic_name(topics.ROBOT_TAP_EVENT)],
                'other topics of a recording republished at their recorded times, so the '
                'tracker sees the taps again; [\'\'] for none',
            ),
            'replay_stamps': declare(
                self,
                'replay_stamps',
                'recorded',
                'stamps of replayed messages: recorded '
                '(as in the file, like ros2 bag play) or now (shifted to replay time)',
                choices=REPLAY_STAMPS,
            ),
            'retry_initial_s': declare(
                self, 'retry_initial_s', 0.5, 'first wait before reopening a failed camera, s'
            ),
            'retry_max_s': declare(
                self,
                'retry_max_s',
                5.0,
                'longest wait between reopening attempts, s (the wait doubles each time)',
            ),
            'stall_after_s': declare(
                self,
                'stall_after_s',
                1.0,
                'a camera with no frame for this long is '
                'reported stalled (status ERROR) while its read is still blocked, s',
            ),
            'status_period_s': declare(
                self, 'status_period_s', 1.0, 'period of ~/status, s', value_range=(0.01, 3600.0)
            ),
        }
        if not p['frame_rate'] > 0:
            raise ValueError(f'frame_rate must be > 0, got {p["frame_rate"]}')
        if not math.isnan(p['exposure']) and p['exposure'] <= 0:
            raise ValueError(f'exposure must be > 0 (or NaN to leave it), got {p["exposure"]}')
        settings = CaptureSettings(
            encoding=p['encoding'],
            width=p['width'],
            height=p['height'],
            drop_frames=p['drop_frames'],
            at_end=p['at_end'],
            rate=p['replay_rate'],
            retry_initial_s=p['retry_initial_s'],
            retry_max_s=p['retry_max_s'],
            stall_after_s=p['stall_after_s'],
        )
        settings.validate()
        self._frame_id = p['frame_id']
        self._encoding = p['encoding']
        self._replay_now = p['replay_stamps'] == 'now'
        self._health = HealthCounters()
        clock = lambda: self.get_clock().now().nanoseconds  # noqa: E731 - stamps from the node's clock
        if source is None:
            try:
                source = open_source(
                    p['source'],
                    width=p['width'],
                    height=p['height'],
                    fps=p['frame_rate'],
                    exposure=p['exposure'],
                    brightness=p['brightness'],
                    contrast=p['contrast'],
                    image_topic=p['replay_image_topic'],
                    passthrough_topics=[t for t in p['replay_topics'] if t],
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
            settings,
            self._publish_frame,
            self._publish_passthrough,
            self._log_event,
            clock=clock,
        )
        self.create_timer(p['status_period_s'], self._publish_status)
        self.get_logger().info(
            f'publishing {source.description} on {self._image_pub.topic_name} as {self._encoding}'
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
            image, self._encoding, ns_to_stamp(self._stamp(frame)), self._frame_id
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

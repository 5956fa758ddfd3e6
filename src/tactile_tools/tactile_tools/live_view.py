"""ROS 2 node: the Foxglove live view of the tactile graph (WebSocket server, optional MCAP file).

``ros2 run tactile_tools live_view [--mcap FILE]`` serves ws://127.0.0.1:8765 (parameters
``host``, ``port``) with the channels of ``live_view_core.CHANNELS``: the camera and debug
images, the marker field as image annotations, predictions as time series and densities,
decisions, a 3D scene and every node's ``~/status``. With ``mcap_path`` (or ``--mcap``) the
same channels also go to an MCAP file, finished on Ctrl-C.

It costs the graph nothing it needs: every subscription is best-effort keep-last (sensor-data
QoS, so publishers never wait for it), the image and marker topics are subscribed only while a
viewer (or the MCAP file) watches their channel, so the tracker renders no debug image for
nobody, and a slow viewer loses its oldest messages (``message_backlog`` per client) instead of
queueing them. Viewers talk to the foxglove-sdk server only; nothing they send reaches this
node's callbacks. The logic lives in the ROS-free ``live_view_core``.
"""

from __future__ import annotations

import argparse
import sys
import time

import foxglove
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.utilities import remove_ros_args
from sensor_msgs.msg import Image
from tactile_common.conversions import stamp_to_ns
from tactile_common.health import HealthCounters
from tactile_common.node_support import spin_node, status_message
from tactile_common.parameter_table import declare_table, parameter, parameter_table
from tactile_common.qos import SENSOR_QOS, STATUS_QOS

from tactile_common import topics
from tactile_msgs.msg import Decision, MarkerFrame, TactilePrediction, TapObservation

from . import live_view_core as core
from .plate_geometry import load_plate_geometry

_STATUS_TYPE = 'diagnostic_msgs/msg/DiagnosticStatus'


@parameter_table
class LiveViewParameters:
    """The live view's parameters, all read-only (the server and channels are made at start)."""

    host: str = parameter(
        '127.0.0.1',
        'address the WebSocket server binds to; 127.0.0.1 = this machine only, 0.0.0.0 = every '
        'interface (anyone on the network can watch, no authentication)',
    )
    port: int = parameter(8765, 'WebSocket port (0 = any free port)', value_range=(0, 65535))
    mcap_path: str = parameter(
        '',
        'also write every channel to this MCAP file (written as FILE.partial, renamed on a '
        'clean stop; --mcap FILE sets it); empty = no file',
    )
    message_backlog: int = parameter(
        32,
        'messages buffered per viewer (all channels together); a viewer that falls further '
        'behind loses the oldest instead of the node queueing them',
        value_range=(1, 100000),
    )
    marker_full_scale_px: float = parameter(
        10.0,
        'marker displacement drawn in the hottest colour',
        unit='px',
        value_range=(0.1, 1000.0),
    )
    density_points: int = parameter(
        200, 'samples of each drawn mixture density', value_range=(2, 100000)
    )
    scene_period_s: float = parameter(
        0.2, 'time between 3D scene updates', unit='s', value_range=(0.01, 60.0)
    )
    entropy_quantity: str = parameter(
        'position',
        'quantity whose entropy colours the taps in the 3D scene',
        choices=core.QUANTITIES,
    )
    scene_file: str = parameter(
        '',
        "stimulus plate layout (a scene YAML; the rig's plate is laid out as the sim's); "
        'empty = the sim_scene.yaml installed with tactile_common',
    )
    tip_radius: float = parameter(
        0.020,
        'radius of the TacTip hemisphere drawn in the 3D scene',
        unit='m',
        value_range=(0.001, 0.2),
    )


class LiveViewNode(Node):
    """Thin ROS wrapper: subscriptions -> live_view_core -> Foxglove channels."""

    def __init__(self, **kwargs):
        super().__init__('live_view', **kwargs)
        self.params = p = declare_table(self, LiveViewParameters)
        try:
            plate = load_plate_geometry(p.scene_file or None, p.tip_radius)
        except ValueError as error:
            raise ValueError(f'scene_file: {error}') from error

        self._health = HealthCounters()
        self._view = core.LiveView(
            plate, p.marker_full_scale_px, p.density_points, p.entropy_quantity
        )
        self._foxglove_context = foxglove.Context()
        self._channels = core.make_channels(self._foxglove_context)
        self._mcap = self._open_mcap()
        try:
            self._server = foxglove.start_server(
                name='tactile live view',
                host=p.host,
                port=p.port,
                context=self._foxglove_context,
                message_backlog_size=p.message_backlog,
            )
        except Exception as error:  # the SDK raises its own error types for a busy port
            self._close_mcap()
            raise ValueError(f'cannot serve on {p.host}:{p.port}: {error}') from error
        self.get_logger().info(
            f'Foxglove live view on ws://{p.host}:{self._server.port}'
            + (f', writing {p.mcap_path}' if p.mcap_path else '')
        )

        # Topic -> (type, callback, channel whose viewers it feeds): subscribed only while watched.
        self._lazy = {
            topics.IMAGE_RAW: (Image, self._on_image, '/tactip/image_raw'),
            topics.DEBUG_IMAGE: (Image, self._on_image, '/tactip/debug_image'),
            topics.DISPLACEMENT: (MarkerFrame, self._on_markers, '/view/markers'),
        }
        self._lazy_subs = {}
        self._status_subs = {}
        self.create_subscription(TapObservation, topics.TAP_OBSERVATION, self._on_tap, SENSOR_QOS)
        self.create_subscription(
            TactilePrediction, topics.PREDICTION, self._on_prediction, SENSOR_QOS
        )
        self.create_subscription(Decision, topics.DECISION, self._on_decision, SENSOR_QOS)
        self.create_subscription(PoseStamped, topics.ROBOT_POSE, self._on_pose, SENSOR_QOS)
        self._pub_status = self.create_publisher(DiagnosticStatus, topics.STATUS, STATUS_QOS)
        self.create_timer(0.2, self._follow_viewers)
        self.create_timer(p.scene_period_s, self._publish_scene)
        self.create_timer(1.0, self._on_second)
        self._follow_viewers()

    # --- MCAP file -----------------------------------------------------------------------

    def _open_mcap(self):
        return (
            core.open_mcap_file(self.params.mcap_path, self._foxglove_context)
            if self.params.mcap_path
            else None
        )

    def _close_mcap(self) -> None:
        if self._mcap is not None:
            core.finish_mcap_file(self._mcap, self.params.mcap_path)
            self._mcap = None

    def destroy_node(self):
        server = getattr(self, '_server', None)
        if server is not None:
            server.stop()
            self._server = None
        if getattr(self, '_mcap', None) is not None:
            self._close_mcap()
            # After Ctrl-C the context is gone, and with it the logger's /rosout publisher.
            print(f'live_view: wrote {self.params.mcap_path}', file=sys.stderr, flush=True)
        return super().destroy_node()

    # --- subscriptions that follow the viewers -------------------------------------------

    def _follow_viewers(self) -> None:
        """Subscribe to an image or marker topic while its channel has a viewer, else not."""
        for topic, (msg_type, callback, channel) in self._lazy.items():
            watched = self._channels[channel].has_sinks()
            if watched and topic not in self._lazy_subs:
                self._lazy_subs[topic] = self.create_subscription(
                    msg_type, topic, self._bind(callback, channel), SENSOR_QOS
                )
            elif not watched and topic in self._lazy_subs:
                self.destroy_subscription(self._lazy_subs.pop(topic))

    @staticmethod
    def _bind(callback, channel):
        return lambda msg: callback(msg, channel)

    def _discover_status_topics(self) -> None:
        for name, types in self.get_topic_names_and_types():
            if (
                name.endswith('/status')
                and _STATUS_TYPE in types
                and name not in self._status_subs
            ):
                self._status_subs[name] = self.create_subscription(
                    DiagnosticStatus,
                    name,
                    lambda msg, topic=name: self._on_status(msg, topic),
                    SENSOR_QOS,
                )

    # --- callbacks -----------------------------------------------------------------------

    def _show(self, what: str, convert, *args, log_time=None) -> None:
        """Log what a core conversion returns; count and rate-limit-log what it rejects."""
        try:
            outputs = convert(*args)
        except core.ViewInputError as error:
            if self._health.reject(error.reason):
                self.get_logger().warning(
                    f'{what} not shown ({error.reason}): {error} '
                    f'[{self._health.rejected[error.reason]} so far; repeats silenced for '
                    f'{self._health.warn_period_s:g} s]'
                )
            return
        self._health.accept(what)
        for topic, payload in outputs:
            self._channels[topic].log(payload, log_time=log_time)

    @staticmethod
    def _log_time(msg) -> int | None:
        return stamp_to_ns(msg.header.stamp) or None

    def _on_image(self, msg: Image, channel: str) -> None:
        self._show(channel, self._view.image, channel, msg, log_time=self._log_time(msg))

    def _on_markers(self, msg: MarkerFrame, channel: str) -> None:
        self._show('markers', self._view.markers, msg, log_time=self._log_time(msg))

    def _on_prediction(self, msg: TactilePrediction) -> None:
        self._show('predictions', self._view.prediction, msg, log_time=self._log_time(msg))

    def _on_decision(self, msg: Decision) -> None:
        self._show('decisions', self._view.decision, msg, log_time=self._log_time(msg))

    def _on_tap(self, msg: TapObservation) -> None:
        self._show('taps', self._view.tap, msg)

    def _on_pose(self, msg: PoseStamped) -> None:
        self._show('poses', self._view.pose, msg)

    def _on_status(self, msg: DiagnosticStatus, topic: str) -> None:
        self._show('statuses', self._view.status, topic, msg, time.monotonic())

    # --- timers --------------------------------------------------------------------------

    def _publish_scene(self) -> None:
        if self._channels['/view/scene'].has_sinks():
            self._show('scenes', self._view.scene)

    def _on_second(self) -> None:
        self._discover_status_topics()
        if self._channels['/view/health'].has_sinks():
            self._show('health', self._view.health, time.monotonic())
        watched = sorted(topic for topic, ch in self._channels.items() if ch.has_sinks())
        values = {
            'url': f'ws://{self.params.host}:{self._server.port}',
            'mcap_path': self.params.mcap_path,
            'watched_channels': len(watched),
            'subscribed_topics': ','.join(sorted(self._lazy_subs)),
            'status_topics': len(self._status_subs),
            **self._health.snapshot(),
        }
        self._pub_status.publish(
            status_message(
                self.get_name(),
                'ok',
                f'serving {len(watched)} watched channels of {len(self._channels)}',
                values,
            )
        )


def main(args=None):
    argv = remove_ros_args(args if args is not None else sys.argv)[1:]
    parser = argparse.ArgumentParser(
        prog='live_view', description='Foxglove live view of the tactile graph.'
    )
    parser.add_argument('--mcap', help='also write the channels to this MCAP file')
    options = parser.parse_args(argv)
    overrides = [Parameter('mcap_path', value=options.mcap)] if options.mcap else []
    return spin_node(lambda: LiveViewNode(parameter_overrides=overrides), args)


if __name__ == '__main__':
    sys.exit(main())

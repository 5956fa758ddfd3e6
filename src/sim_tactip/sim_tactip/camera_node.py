"""sim_camera: the simulated TacTip camera as a ROS 2 node.

Renders the tip at the simulated sensor pose (from the simulated controller
on /sim/sensor_pose, or the ``initial_pose`` parameter until one arrives) at
``rate_hz`` and publishes it like the real camera on /tactip/image_raw
(mono8, SENSOR_QOS, frame_id 'tactip_camera'), with the ground-truth marker
positions of the same frame on /tactip/sim/markers (tactile_msgs/MarkerFrame,
same header). Bad poses are rejected, counted and reported on ~/status.
"""

from __future__ import annotations

import math
import time

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from sensor_msgs.msg import Image
from tactile_common.conversions import float32_array, yaw_and_tilt
from tactile_common.health import HealthCounters
from tactile_common.image_conversion import numpy_to_image
from tactile_common.node_support import declare, spin_node, status_message
from tactile_common.qos import SENSOR_QOS, STATUS_QOS

from tactile_common import topics
from tactile_msgs.msg import MarkerFrame

from .scene import SceneConfig, SceneError
from .sim import NoiseModel, TacTipSim

FRAME_ID = 'tactip_camera'
WORK_FRAME = 'work'
MAX_TILT = math.radians(5.0)


class SimCameraNode(Node):
    """Publishes simulated TacTip frames and their ground-truth markers."""

    def __init__(self, **kwargs):
        super().__init__('sim_camera', **kwargs)
        # rate, noise and frame_id take effect at once; seed, scene and start pose are read-only.
        self.rate_hz = declare(
            self,
            'rate_hz',
            30.0,
            'Frame rate of the simulated camera (Hz)',
            value_range=(0.1, 200.0),
            on_change=self._set_rate,
        )
        seed = declare(self, 'seed', 0, 'Seed of the marker, pose and image noise')
        declare(
            self,
            'noise',
            True,
            'Add eq. (1) marker noise per frame (false: exact)',
            on_change=lambda _value: self._set_noise(),
        )
        declare(
            self,
            'marker_noise_px',
            NoiseModel().marker_sigma_px,
            'Marker position noise per frame and coordinate (px)',
            value_range=(0.0, 5.0),
            on_change=lambda _value: self._set_noise(),
        )
        scene_file = declare(
            self, 'scene_file', '', 'Scene YAML (empty: the one installed with tactile_common)'
        )
        self.frame_id = declare(
            self,
            'frame_id',
            FRAME_ID,
            'frame_id of published images',
            on_change=lambda value: setattr(self, 'frame_id', value),
        )
        try:
            config = SceneConfig.resolve(scene_file or None)
        except SceneError as error:
            raise ValueError(str(error)) from error
        p = config.initial_pose
        initial = list(
            declare(
                self,
                'initial_pose',
                [float(p['x']), float(p['y']), float(p['z']), float(p['theta'])],
                'Sensor pose [x, y, z, theta] (work frame, m, rad) used until /sim/sensor_pose '
                'arrives (default from the scene file: 20 mm above stimulus 5)',
            )
        )
        if len(initial) != 4 or not all(math.isfinite(v) for v in initial):
            raise ValueError(f'initial_pose needs 4 finite values [x, y, z, theta], got {initial}')
        self.sim = TacTipSim(seed=int(seed), scene=config, noise=self._noise_model())
        self.sim.set_pose(*initial)
        self.health = HealthCounters()
        self.frames = 0
        self.last_pose_time = None
        self._image_pub = self.create_publisher(Image, topics.IMAGE_RAW, SENSOR_QOS)
        self._marker_pub = self.create_publisher(MarkerFrame, topics.SIM_MARKERS, SENSOR_QOS)
        self._status_pub = self.create_publisher(DiagnosticStatus, topics.STATUS, STATUS_QOS)
        self.create_subscription(PoseStamped, topics.SIM_SENSOR_POSE, self._on_pose, SENSOR_QOS)
        self._frame_timer = self.create_timer(1.0 / self.rate_hz, self._on_frame)
        self.create_timer(1.0, self._publish_status)
        self.get_logger().info(f'sim_camera at {self.rate_hz} Hz, pose {initial}')

    def _noise_model(self) -> NoiseModel:
        if not self.get_parameter('noise').value:
            return NoiseModel.none()
        return NoiseModel(marker_sigma_px=float(self.get_parameter('marker_noise_px').value))

    def _set_noise(self) -> None:
        self.sim.noise = self._noise_model()

    def _set_rate(self, rate_hz: float) -> None:
        self.rate_hz = rate_hz
        self._frame_timer.timer_period_ns = int(1e9 / rate_hz)
        self._frame_timer.reset()

    def _on_pose(self, msg: PoseStamped) -> None:
        p = msg.pose.position
        try:
            if msg.header.frame_id not in (WORK_FRAME, ''):
                raise ValueError(
                    f"frame_id {msg.header.frame_id!r} is not '{WORK_FRAME}'", 'wrong_frame'
                )
            if not all(math.isfinite(v) for v in (p.x, p.y, p.z)):
                raise ValueError('position is not finite', 'not_finite')
            try:
                q = msg.pose.orientation
                yaw, tilt = yaw_and_tilt(q.w, q.x, q.y, q.z)
            except ValueError as error:
                raise ValueError(str(error), 'bad_quaternion') from error
            if tilt > MAX_TILT:
                raise ValueError(
                    f'tip tilted {math.degrees(tilt):.1f} deg: the simulation only yaws the tip',
                    'tilted',
                )
        except ValueError as error:
            message, reason = error.args if len(error.args) == 2 else (str(error), 'bad_pose')
            if self.health.reject(reason):
                self.get_logger().warning(f'rejected sensor pose: {message}')
            return
        self.sim.set_pose(p.x, p.y, p.z, yaw)
        self.health.accept('poses')
        self.last_pose_time = time.monotonic()

    def _on_frame(self) -> None:
        stamp = self.get_clock().now().to_msg()
        positions = self.sim.marker_positions()
        image = self.sim.render(positions)
        msg = numpy_to_image(image, 'mono8', stamp, self.frame_id)
        markers = MarkerFrame()
        markers.header = msg.header
        markers.n_markers = markers.n_tracked = self.sim.n_markers
        markers.positions = float32_array(positions)
        markers.displacement = float32_array(positions - self.sim.reference_positions())
        markers.tracked = [True] * self.sim.n_markers
        self._image_pub.publish(msg)
        self._marker_pub.publish(markers)
        self.frames += 1
        self.health.accept('frames')

    def _publish_status(self) -> None:
        x, y, z, theta = self.sim.pose
        values = self.health.snapshot()
        values.update(
            {
                'pose_x_m': f'{x:.5f}',
                'pose_y_m': f'{y:.5f}',
                'pose_z_m': f'{z:.5f}',
                'pose_theta_rad': f'{theta:.4f}',
                'contact': str(self.sim.contact()),
                'pose_source': 'controller' if self.last_pose_time else 'initial_pose',
            }
        )
        level = 'warn' if self.health.total_rejected else 'ok'
        text = f'{self.frames} frames; {values["pose_source"]} pose'
        self._status_pub.publish(status_message(self.get_name(), level, text, values))

    def destroy_node(self):
        self.sim.close()
        return super().destroy_node()


def main(args=None):
    return spin_node(lambda: SimCameraNode(), args)


if __name__ == '__main__':
    main()

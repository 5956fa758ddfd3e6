"""``sim_controller``: the simulated IRB 120 controller as a node.

The protocol server and the arm live in sim_core (ROS-free); this node only
reads parameters, publishes the simulated sensor pose on /sim/sensor_pose
(~50 Hz while moving, ~5 Hz idle) for sim_tactip's camera, and ~/status.

With ``sim_speed`` set ('max' or N) it owns the rig's time: the arm moves on a
SimClock that a ClockDriver thread steps (sim_clock), each step published on /clock
(and, while moving, the pose at that time); the graph runs with use_sim_time.
"""

from __future__ import annotations

import math
import threading

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from rosgraph_msgs.msg import Clock
from tactile_common.conversions import stamp_to_s
from tactile_common.node_support import declare, spin_node, status_message
from tactile_common.qos import EVENT_QOS, SENSOR_QOS, STATUS_QOS

from tactile_common import topics
from tactile_msgs.msg import MarkerFrame

from . import transforms
from .ros_mapping import frame_from_list, pose_stamped
from .sim_clock import ClockDriver, FrameGate, SimClock, WallClock, parse_speed
from .sim_core import Faults, KinematicArm, SimController, parse_codes
from .transforms import Frame

#: fault.* parameters naming command codes, and what the server does to those commands.
FAULT_CODES = {
    'nack_codes': 'command codes to NACK, e.g. "2,9"',
    'garbage_codes': 'command codes answered with garbage',
    'short_reply_codes': 'command codes answered with half a reply, then closed',
}
FAULT_PARAMETERS = ('refuse_connections', 'drop_on_command', 'reply_delay', *FAULT_CODES)


class SimControllerNode(Node):
    def __init__(self, **kwargs):
        super().__init__('sim_controller', **kwargs)
        port = declare(
            self,
            'port',
            5000,
            'TCP port on 127.0.0.1 (0: any free port, reported in ~/status)',
            value_range=(0, 65535),
        )
        initial = declare(
            self,
            'initial_pose',
            [0.0, 0.0, 0.030, 0.0],
            'initial sensor pose [x, y, z (m), theta (rad)] in the work frame '
            '(default 20 mm above stimulus 5, as sim_camera)',
        )
        workspace = declare(
            self,
            'workspace',
            [-0.38, 0.38, -0.20, 0.20, 0.003, 0.30],
            'controller-side limits for the sensor [xmin, xmax, ymin, ymax, zmin, zmax] (m): '
            'moves leaving it are NACKed, as the RAPID module does',
        )
        sensor_tool = declare(
            self,
            'sensor_tool',
            [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
            'sensor apex in the flange frame [x, y, z (m), qw, qx, qy, qz]',
        )
        linear_speed = declare(self, 'linear_speed', 0.020, 'speed before any SET_SPEED (m/s)')
        angular_speed = declare(
            self, 'angular_speed', math.radians(30.0), 'angular speed before any SET_SPEED (rad/s)'
        )
        # The arm's start, limits and the server are fixed at start; frame_id, the idle rate
        # and the faults take effect at once (a test can inject a fault into a running graph).
        self.frame_id = declare(
            self,
            'frame_id',
            'work',
            'frame_id of the published sensor pose',
            on_change=lambda value: setattr(self, 'frame_id', value),
        )
        moving_rate = declare(
            self,
            'moving_rate',
            50.0,
            'sensor pose rate while moving (Hz)',
            value_range=(0.1, 1000.0),
        )
        idle_rate = declare(
            self,
            'idle_rate',
            5.0,
            'sensor pose rate while still (Hz)',
            value_range=(0.1, 1000.0),
            on_change=lambda value: setattr(self, '_idle_period_ns', int(1e9 / value)),
        )
        info_text = declare(
            self,
            'info_text',
            'ABB IRB 120 simulated controller, abb_rapid_bridge',
            'reply to the INFO command (ASCII)',
        )

        def fault(name, default, description, **constraints):
            return declare(
                self,
                'fault.' + name,
                default,
                'fault: ' + description,
                on_change=lambda _value: setattr(self.server, 'faults', self._faults()),
                **constraints,
            )

        fault(
            'refuse_connections',
            0,
            'reset the first N connections at once',
            value_range=(0, 1_000_000),
        )
        fault(
            'drop_on_command',
            0,
            'drop the connection during the N-th command (moves: half-way); 0 off',
            value_range=(0, 1_000_000),
        )
        fault('reply_delay', 0.0, 'delay every reply by this (s)', value_range=(0.0, 60.0))
        for name, description in FAULT_CODES.items():
            fault(name, '', description, validate=parse_codes)
        speed = parse_speed(
            declare(
                self,
                'sim_speed',
                '',
                "simulated time: '' real time (no /clock), 'max' as fast as the graph keeps "
                "up, or N (x the wall clock); the graph's nodes need use_sim_time",
                validate=parse_speed,
            )
        )
        frame_rate = declare(
            self,
            'sim_frame_rate',
            30.0,
            "simulated time's step while the arm is still (Hz): sim_camera's rate_hz",
            value_range=(1.0, 1000.0),
        )
        motion_step = declare(
            self,
            'sim_motion_step',
            5.0,
            "at sim_speed 'max', the longest step of simulated time while the arm moves (s; "
            'the live view sees a moving arm once a step)',
            value_range=(0.001, 10.0),
        )
        frame_timeout = declare(
            self,
            'sim_frame_timeout',
            0.25,
            "wall seconds a step waits for its frame to be had (the tracker's "
            "displacement, else the camera's markers) before time goes on",
            value_range=(0.001, 10.0),
        )
        handoff = declare(
            self,
            'sim_handoff',
            0.02,
            "at sim_speed 'max', wall seconds a move's end waits for the next move before "
            'simulated time goes on (back-to-back moves: no time between them)',
            value_range=(0.0, 1.0),
        )
        faults = self._faults()
        if len(initial) != 4:
            raise ValueError(f'initial_pose needs [x, y, z, theta], got {list(initial)}')
        try:
            info_text.encode('ascii')
        except UnicodeEncodeError:
            raise ValueError('info_text must be ASCII') from None
        start = Frame(initial[:3], transforms.from_yaw(initial[3]))
        self.sim_clock = SimClock() if speed else None
        clock = self.sim_clock or WallClock()
        arm = KinematicArm(
            start,
            workspace,
            frame_from_list(sensor_tool, 'sensor_tool'),
            linear_speed=linear_speed,
            angular_speed=angular_speed,
            clock=clock.now,
        )
        self._pose_pub = self.create_publisher(PoseStamped, topics.SIM_SENSOR_POSE, EVENT_QOS)
        # the final pose of every move goes out at once, not at the next idle tick
        self.server = SimController(
            arm,
            port=port,
            faults=faults,
            info_text=info_text,
            on_motion_end=self._publish_now,
            clock=clock,
        ).start()
        self.get_logger().info(f'simulated controller listening on 127.0.0.1:{self.server.port}')

        self._status_pub = self.create_publisher(DiagnosticStatus, '~/status', STATUS_QOS)
        self._idle_period_ns = int(1e9 / idle_rate)
        self._last_publish_ns = 0
        self.create_timer(1.0 / moving_rate, self._publish_pose)
        self.create_timer(1.0, self._publish_status)
        self.driver = None
        if self.sim_clock is not None:
            self._start_clock(speed, 1.0 / frame_rate, motion_step, frame_timeout, handoff)

    # ---- simulated time ----

    def _start_clock(self, speed, frame_period, motion_step, frame_timeout, handoff):
        """/clock, the frame gates and the driver thread that steps simulated time."""
        self._clock_pub = self.create_publisher(
            Clock, '/clock', QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
        )
        # a step's frame has been had: the tracker's displacement (the frame went all the way
        # through), or the camera's markers when no tracker runs; nobody: a 1 ms floor
        self._gates = []
        for topic in (topics.DISPLACEMENT, topics.SIM_MARKERS):
            gate = FrameGate(frame_timeout)
            self._gates.append((self.resolve_topic_name(topic), gate))
            self.create_subscription(
                MarkerFrame,
                topic,
                lambda msg, g=gate: g.had(stamp_to_s(msg.header.stamp)),
                SENSOR_QOS,
            )
        arm = self.server.arm
        self.driver = ClockDriver(
            self.sim_clock,
            speed,
            frame_period,
            max(motion_step, frame_period),
            arm.motion_end,
            self._publish_time,
            self._wait_frame,
            handoff_s=handoff,
        )
        self._driver_stop = threading.Event()
        self._driver_thread = threading.Thread(
            target=self.driver.run, args=(self._driver_stop,), name='sim-clock', daemon=True
        )
        self._driver_thread.start()
        self.get_logger().info(
            f"simulated time at {'max' if math.isinf(speed) else f'{speed:g}x'} speed, "
            f'{1.0 / frame_period:g} Hz frames'
        )

    def _wait_frame(self, t: float) -> bool:
        for topic, gate in self._gates:
            if self.count_publishers(topic):
                return gate.wait(t)
        self._driver_stop.wait(0.001)
        return True

    def _publish_time(self, t: float, moving: bool) -> None:
        """The pose at t first (the camera renders the latest pose), then the time itself."""
        stamp = Time(nanoseconds=round(t * 1e9)).to_msg()
        if moving:
            self._last_publish_ns = round(t * 1e9)
            self._pose_pub.publish(
                pose_stamped(self.server.arm.sensor_pose(t), stamp, self.frame_id)
            )
        self._clock_pub.publish(Clock(clock=stamp))

    def _now(self) -> Time:
        """The controller's time: simulated when it owns it (its own node clock lags a step)."""
        if self.sim_clock is not None:
            return Time(nanoseconds=round(self.sim_clock.now() * 1e9))
        return self.get_clock().now()

    def _faults(self) -> Faults:
        """The fault.* parameters as the server's Faults."""
        value = {name: self.get_parameter('fault.' + name).value for name in FAULT_PARAMETERS}
        return Faults(
            refuse_connections=value['refuse_connections'],
            drop_on_command=value['drop_on_command'],
            reply_delay_s=value['reply_delay'],
            **{name: parse_codes(value[name]) for name in FAULT_CODES},
        )

    def _publish_pose(self):
        now = self._now()
        if (
            self.server.arm.moving()
            or now.nanoseconds - self._last_publish_ns >= self._idle_period_ns
        ):
            self._publish_now()

    def _publish_now(self):
        now = self._now()
        self._last_publish_ns = now.nanoseconds
        self._pose_pub.publish(
            pose_stamped(self.server.arm.sensor_pose(), now.to_msg(), self.frame_id)
        )

    def _publish_status(self):
        s = self.server.stats
        values = {
            'port': self.server.port,
            'connections': s.connections,
            'refused': s.refused,
            'commands': s.commands,
            'nacks': s.nacks,
            'faults_injected': s.faults_injected,
            'bytes_received': s.bytes_received,
            'bytes_sent': s.bytes_sent,
            'moving': self.server.arm.moving(),
            'last_error': s.last_error,
        }
        if self.driver is not None:
            values.update(
                {
                    'sim_time_s': f'{self.sim_clock.now():.3f}',
                    'sim_steps': self.driver.steps,
                    'sim_frames_late': self.driver.frames_late,
                    'sim_behind': self.driver.behind,
                }
            )
        level = 'warn' if s.last_error else 'ok'
        message = f'listening on 127.0.0.1:{self.server.port}' + (
            f'; {s.last_error}' if s.last_error else ''
        )
        self._status_pub.publish(status_message(self.get_name(), level, message, values))

    def destroy_node(self):
        if self.driver is not None:
            self._driver_stop.set()
            self._driver_thread.join(timeout=5.0)
        self.server.stop()
        return super().destroy_node()


def main(args=None):
    return spin_node(lambda: SimControllerNode(), args)


if __name__ == '__main__':
    raise SystemExit(main())

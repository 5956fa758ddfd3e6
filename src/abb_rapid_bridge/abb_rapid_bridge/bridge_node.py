"""``bridge_node``: the IRB 120 (or the sim controller) as ROS interfaces.

- action /robot/tap (tactile_msgs/action/Tap), one goal at a time; events on
  /robot/tap_event (STARTED, AT_DEPTH, DONE, FAILED) with EVENT_QOS
- service /robot/move_to (tactile_msgs/srv/MoveTo)
- /robot/pose (geometry_msgs/PoseStamped), polled while idle
- ~/status (diagnostic_msgs/DiagnosticStatus), once a second

Logic lives in bridge_core (ROS-free). Blocking socket work runs in the
"motion" callback group while the pose, reconnect and status timers run in
their own groups of a MultiThreadedExecutor, so a tap never stalls them.
"""

from __future__ import annotations

import functools
import math
import threading

from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from tactile_common.health import HealthCounters
from tactile_common.node_support import declare, pending_value, spin_node, status_message
from tactile_common.qos import EVENT_QOS, STATUS_QOS
from tactile_common.sim_time import clock_wait

from tactile_common import topics
from tactile_msgs.action import Tap
from tactile_msgs.msg import TapEvent
from tactile_msgs.srv import MoveTo

from . import bridge_core as bc
from . import client as rc
from .ros_mapping import frame_from_list, pose_stamped, pose_to_frame
from .safety import Limits

#: Parameters that make up bc.TapSettings.
TAP_SETTINGS = tuple(bc.TapSettings.__dataclass_fields__)


class BridgeNode(Node):
    def __init__(self, **kwargs):
        super().__init__('bridge', **kwargs)
        # Connection, frames and the poll rate are fixed at start (read-only); limits, speeds,
        # tap settings and frame_id take effect at once: the next goal is checked against them.
        host = declare(
            self, 'controller_ip', '127.0.0.1', 'IP of the RAPID server (IRC5 or sim_controller)'
        )
        port = declare(self, 'port', 5000, 'TCP port of the RAPID server', value_range=(1, 65535))
        connect_timeout = declare(
            self, 'connect_timeout', 2.0, 'TCP connect timeout (s)', value_range=(0.01, 60.0)
        )
        reply_timeout = declare(
            self,
            'reply_timeout',
            2.0,
            'timeout of a non-motion reply (s); moves get expected duration x margin + this',
            value_range=(0.01, 60.0),
        )
        backoff = declare(
            self,
            'reconnect_backoff',
            [0.5, 5.0],
            'reconnect delay [first, longest] (s), doubling after each failed attempt',
        )
        set_frames = declare(
            self,
            'set_frames_on_connect',
            False,
            'send tool and work_object to the controller at every connect',
        )
        tool = declare(
            self,
            'tool',
            [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
            'TCP in the flange frame [x, y, z (m), qw, qx, qy, qz] (with set_frames_on_connect)',
        )
        work_object = declare(
            self,
            'work_object',
            [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
            'work frame in the robot frame [x, y, z (m), qw, qx, qy, qz] (with '
            'set_frames_on_connect)',
        )
        pose_rate = declare(
            self,
            'pose_rate',
            10.0,
            'rate of /robot/pose polls while idle (Hz)',
            value_range=(0.1, 100.0),
        )
        if len(backoff) != 2:
            raise ValueError('reconnect_backoff needs two numbers [first, longest]')

        self._motion_ready = False

        def live(name, default, description, **constraints):
            """A limit, speed or tap setting: checked with all the others, then in force."""
            return declare(
                self,
                name,
                default,
                description,
                validate=lambda _value: self._motion_settings(),
                on_change=lambda _value: self._apply_motion_settings(),
                **constraints,
            )

        live(
            'workspace',
            [-0.33, 0.33, -0.10, 0.10, 0.005, 0.10],
            'allowed TCP box in the work frame [xmin, xmax, ymin, ymax, zmin, zmax] (m)',
        )
        live(
            'max_tilt',
            math.radians(2.0),
            'largest tool tilt from vertical (rad)',
            value_range=(0.0, 1.5),
        )
        live('yaw_limits', [-1.75, 1.75], 'allowed tool yaw [min, max] (rad)')
        live('max_speed', 0.050, 'largest linear speed any move may use (m/s)')
        live('max_angular_speed', 1.5, 'largest angular speed (rad/s)')
        live('default_speed', 0.020, 'linear speed of MoveTo requests with speed 0 (m/s)')
        live('angular_speed', 1.0, 'angular speed of every move (rad/s)')
        live(
            'motion_timeout_margin',
            1.5,
            'factor on the expected duration of a move (>= 1)',
            value_range=(1.0, 100.0),
        )
        live('surface_z', 0.010, 'stimulus crest height in the work frame (m)')
        live('clearance', 0.005, 'height above the crest for moves between taps (m)')
        live('max_depth', 0.005, 'deepest indentation below the crest a tap may ask (m)')
        live(
            'settle',
            0.1,
            'time at depth before AT_DEPTH is published (s): the gel and '
            'the camera pipeline settle',
        )
        live('dwell', 0.25, 'time after AT_DEPTH while frames are taken (s; 5 frames at 30 Hz)')
        live('tap_speed', 0.010, 'speed of approach, press and retract (m/s)')
        live('travel_speed', 0.020, 'speed between taps at clearance height (m/s)')
        self.frame_id = declare(
            self,
            'frame_id',
            'work',
            'frame_id of /robot/pose and tap events',
            on_change=lambda value: setattr(self, 'frame_id', value),
        )
        self._motion_ready = True
        limits, self.tap_settings, default_speed, angular_speed, margin = self._motion_settings()
        client = rc.RapidClient(
            host, port, connect_timeout=connect_timeout, reply_timeout=reply_timeout
        )
        self.core = bc.RobotBridge(
            client,
            limits,
            default_speed=default_speed,
            angular_speed=angular_speed,
            motion_timeout_margin=margin,
            reconnect_initial_s=backoff[0],
            reconnect_max_s=backoff[1],
            tool=frame_from_list(tool, 'tool') if set_frames else None,
            work_object=frame_from_list(work_object, 'work_object') if set_frames else None,
            # settle and dwell on the node's clock (simulated under use_sim_time); TCP
            # timeouts and reconnect backoff stay wall-clock: they face a real socket
            wait=functools.partial(clock_wait, self.get_clock()),
        )

        self.health = HealthCounters()
        self._busy_lock = threading.Lock()
        self._busy_with = ''
        self._next_tap_id = 1
        self._last_refusal = ''
        self._was_connected = False

        motion = MutuallyExclusiveCallbackGroup()
        self._tap_events = self.create_publisher(TapEvent, topics.ROBOT_TAP_EVENT, EVENT_QOS)
        self._pose_pub = self.create_publisher(PoseStamped, topics.ROBOT_POSE, EVENT_QOS)
        self._status_pub = self.create_publisher(DiagnosticStatus, '~/status', STATUS_QOS)
        self._action = ActionServer(
            self,
            Tap,
            topics.ROBOT_TAP_ACTION,
            execute_callback=self._execute_tap,
            goal_callback=self._on_goal,
            cancel_callback=lambda _goal: CancelResponse.ACCEPT,
            callback_group=ReentrantCallbackGroup(),
        )
        self.create_service(
            MoveTo, topics.ROBOT_MOVE_SERVICE, self._on_move_to, callback_group=motion
        )
        self.create_timer(
            1.0 / pose_rate, self._poll, callback_group=MutuallyExclusiveCallbackGroup()
        )
        self.create_timer(
            1.0, self._publish_status, callback_group=MutuallyExclusiveCallbackGroup()
        )
        self.get_logger().info(f'bridge to {host}:{port}; workspace {list(limits.box)} m')

    # ---- live limits, speeds and tap settings ----

    def _motion_settings(self):
        """(Limits, TapSettings, default_speed, angular_speed, margin) as the parameters will be
        if the set under way succeeds; ValueError with the reason when they do not fit together.
        """
        if not self._motion_ready:
            return None  # still declaring: checked once every parameter exists
        value = functools.partial(pending_value, self)
        yaw_limits = value('yaw_limits')
        if len(yaw_limits) != 2:
            raise ValueError(f'yaw_limits needs two numbers [min, max], got {list(yaw_limits)}')
        limits = Limits(
            box=tuple(value('workspace')),
            max_tilt=value('max_tilt'),
            yaw_min=yaw_limits[0],
            yaw_max=yaw_limits[1],
            max_speed=value('max_speed'),
            max_angular_speed=value('max_angular_speed'),
        )
        tap = bc.TapSettings(**{name: value(name) for name in TAP_SETTINGS})
        angular_speed = value('angular_speed')
        for name in ('default_speed', 'tap_speed', 'travel_speed'):
            try:
                limits.check_speed(value(name), angular_speed)
            except ValueError as error:
                raise ValueError(f'{name}: {error}') from None
        margin = value('motion_timeout_margin')
        return limits, tap, value('default_speed'), angular_speed, margin

    def _apply_motion_settings(self):
        limits, tap, default_speed, angular_speed, margin = self._motion_settings()
        self.core.configure_motion(limits, default_speed, angular_speed, margin)
        self.tap_settings = tap
        self.get_logger().info('limits, speeds and tap settings updated: the next goal uses them')

    # ---- busy: one motion request at a time ----

    def _reserve(self, what: str) -> str:
        """'' when reserved for what, else the refusal reason."""
        if not self._busy_lock.acquire(blocking=False):
            return f'busy with {self._busy_with}'
        self._busy_with = what
        return ''

    def _release(self):
        self._busy_with = ''
        self._busy_lock.release()

    def _refuse(self, kind: str, reason: str):
        self._last_refusal = f'{kind}: {reason}'
        if self.health.reject(kind):
            self.get_logger().warning(f'refused {kind}: {reason}')

    # ---- tap action ----

    def _on_goal(self, goal):
        reason = self._reserve(f'tap {self._next_tap_id}')
        if reason:
            self._refuse('tap_busy', reason)
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def _publish_event(self, tap_id: int, phase: int, message: str = ''):
        event = TapEvent(tap_id=tap_id, phase=phase, message=message)
        event.header.stamp = self.get_clock().now().to_msg()
        event.header.frame_id = self.frame_id
        self._tap_events.publish(event)

    def _execute_tap(self, goal_handle):
        tap_id = self._next_tap_id
        self._next_tap_id += 1
        cancel = threading.Event()
        done = threading.Event()

        def watch_cancel():
            # The core waits on an Event; set it only once the goal is CANCELING, so that
            # goal_handle.canceled() below is always a valid transition.
            while not done.wait(0.02):
                if goal_handle.is_cancel_requested:
                    cancel.set()
                    return

        watcher = threading.Thread(target=watch_cancel, daemon=True)
        watcher.start()

        def on_phase(phase, message):
            # The pose first: the tracker labels the tap's observation with the latest /robot/pose.
            self._publish_current_pose()
            self._publish_event(tap_id, phase, message)
            goal_handle.publish_feedback(Tap.Feedback(phase=phase))

        g = goal_handle.request
        try:
            outcome = self.core.tap(
                bc.TapGoal(g.x, g.y, g.theta, g.depth, g.approach_height),
                self.tap_settings,
                on_phase,
                cancel,
            )
        finally:
            done.set()
            watcher.join()
            self._release()
        self._publish_current_pose()
        result = Tap.Result(tap_id=tap_id, success=outcome.success, message=outcome.message)
        if outcome.success:
            self.health.accept('taps')
            goal_handle.succeed()
        elif outcome.cancelled:
            self.health.accept('taps_cancelled')
            goal_handle.canceled()
        else:
            self._refuse('tap_failed', f'tap {tap_id}: {outcome.message}')
            goal_handle.abort()
        return result

    # ---- move service ----

    def _on_move_to(self, request, response):
        reason = self._reserve('move_to')
        if reason:
            self._refuse('move_busy', reason)
            response.success, response.message = False, reason
            return response
        try:
            target = pose_to_frame(request.pose)
            self.core.move_to(target, request.speed, 'move_to target')
            response.success, response.message = True, ''
            self.health.accept('moves')
        except bc.MotionFailed as error:
            self._refuse('move_failed', str(error))
            response.success, response.message = False, str(error)
        except ValueError as error:  # LimitViolation or a bad quaternion: nothing was sent
            self._refuse('move_refused', str(error))
            response.success, response.message = False, f'refused: {error}'
        finally:
            self._release()
        self._publish_current_pose()
        return response

    # ---- timers ----

    def _publish_current_pose(self):
        pose = self.core.pose
        if pose is not None:
            self._pose_pub.publish(
                pose_stamped(pose, self.get_clock().now().to_msg(), self.frame_id)
            )

    def _poll(self):
        if not self.core.connected:
            if self._was_connected:
                self.get_logger().warning(f'controller connection lost: {self.core.last_error}')
            self._was_connected = False
            attempts = self.core.connect_attempts
            if self.core.maybe_reconnect():
                outage = self.core.last_outage_s
                again = '' if outage is None else f' (reconnected after {outage:.1f} s)'
                self.get_logger().info(f'connected: {self.core.info}{again}')
            else:
                if self.core.connect_attempts > attempts and self.health.reject('connect_failed'):
                    self.get_logger().warning(f'{self.core.last_error}; retrying with backoff')
                return
        self._was_connected = True
        if self._busy_lock.locked():
            return  # the motion thread owns the connection; it publishes the pose when done
        if self.core.poll_pose() is not None:
            self._publish_current_pose()

    def _publish_status(self):
        core = self.core
        values = {
            'connected': core.connected,
            'controller': f'{core.client.host}:{core.client.port}',
            'info': core.info,
            'busy_with': self._busy_with,
            'connects': core.connects,
            'connection_losses': core.connection_losses,
            'disconnected_s': _seconds(core.outage_s()),
            'last_outage_s': _seconds(core.last_outage_s),
            'moves': core.moves,
            'commands': core.client.commands,
            'bytes_sent': core.client.bytes_sent,
            'last_error': core.last_error,
            'last_refusal': self._last_refusal,
        }
        values.update(self.health.snapshot())
        if core.connected:
            level, message = 'ok', f'connected to {core.info}'
            if core.last_outage_s is not None:
                message += (
                    f'; reconnected after {core.last_outage_s:.1f} s '
                    f'({core.connection_losses} connection loss(es) so far)'
                )
        else:
            level, message = 'error', f'not connected: {core.last_error}'
        self._status_pub.publish(status_message(self.get_name(), level, message, values))

    def destroy_node(self):
        self.core.close()
        return super().destroy_node()


def _seconds(value: float | None) -> str:
    return '' if value is None else f'{value:.1f}'


def main(args=None) -> int:
    # Multi-threaded: the tap action blocks on motions while pose, reconnect and status timers run.
    return spin_node(
        BridgeNode, args, executor_factory=lambda: MultiThreadedExecutor(num_threads=4)
    )


if __name__ == '__main__':
    raise SystemExit(main())

"""``ros2 run abb_rapid_bridge tap``: command one tap through the bridge, in the paper's units.

Position is across the ridge of a stimulus (mm from its crest line), orientation
in degrees; the goal sent is in the work frame in metres/radians, placed on the
stimulus plate of the scene file (tactile_common.plate). A position beyond the
chosen stimulus's block is refused rather than tapping a neighbour.
Exit code 0 when the tap succeeded, 1 when it failed or was rejected, 2 on bad arguments, 130
when interrupted (Ctrl-C or SIGTERM; a tap the bridge has begun runs to its end there).
"""

from __future__ import annotations

import argparse
import sys

import rclpy
from rclpy.action import ActionClient
from tactile_common.node_support import INTERRUPTED_EXIT, cli_node
from tactile_common.plate import Plate, PlateError
from tactile_common.tap_phase import phase_name

from tactile_common import topics
from tactile_msgs.action import Tap


def goal_from_args(args, plate: Plate) -> Tap.Goal:
    """The Tap goal of the arguments; PlateError for an unknown stimulus or off-block position."""
    x, theta = plate.tap_target(args.stimulus, args.position_mm, args.orientation_deg)
    return Tap.Goal(
        x=x,
        y=args.y_mm / 1000.0,
        theta=theta,
        depth=args.depth_mm / 1000.0,
        approach_height=args.approach_mm / 1000.0,
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog='tap', description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument('--stimulus', type=int, default=5, help='stimulus 1..9 (default 5)')
    parser.add_argument(
        '--position-mm', type=float, default=0.0, help='position across the ridge (mm)'
    )
    parser.add_argument('--orientation-deg', type=float, default=0.0, help='sensor yaw (deg)')
    parser.add_argument('--y-mm', type=float, default=0.0, help='position along the ridge (mm)')
    parser.add_argument(
        '--depth-mm', type=float, default=4.0, help='indentation below the crest (mm, paper: 4)'
    )
    parser.add_argument(
        '--approach-mm',
        type=float,
        default=1.0,
        help='start height above the crest (mm, paper: 1)',
    )
    parser.add_argument(
        '--scene',
        default=None,
        help='scene YAML of the stimulus plate (default: the one installed with tactile_common)',
    )
    parser.add_argument('--action', default=topics.ROBOT_TAP_ACTION, help='Tap action name')
    parser.add_argument(
        '--timeout', type=float, default=60.0, help='seconds to wait for server and result'
    )
    args, ros_args = parser.parse_known_args(argv)
    try:
        goal = goal_from_args(args, Plate.load(args.scene))
    except PlateError as error:
        print(f'tap: {error}', file=sys.stderr)
        return 2

    try:
        with cli_node('tap_cli', ros_args) as node:
            return tap(node, args, goal)
    except KeyboardInterrupt:
        print('tap: interrupted', file=sys.stderr)
        return INTERRUPTED_EXIT


def tap(node, args, goal) -> int:
    """Send the goal and wait for its result; the exit code."""
    client = ActionClient(node, Tap, args.action)
    if not client.wait_for_server(timeout_sec=args.timeout):
        print(
            f'tap: no Tap action server on {args.action} within {args.timeout:g} s',
            file=sys.stderr,
        )
        return 1
    print(
        f'tap: goal x={goal.x * 1000:.1f} mm y={goal.y * 1000:.1f} mm '
        f'theta={args.orientation_deg:.1f} deg '
        f'depth={args.depth_mm:.1f} mm approach={args.approach_mm:.1f} mm'
    )

    def feedback(msg):
        print(f'tap: phase {phase_name(msg.feedback.phase)}', flush=True)

    future = client.send_goal_async(goal, feedback_callback=feedback)
    rclpy.spin_until_future_complete(node, future, timeout_sec=args.timeout)
    handle = future.result()
    if handle is None or not handle.accepted:
        print(
            'tap: goal rejected (bridge busy or not ready; see /bridge/status)',
            file=sys.stderr,
        )
        return 1
    result_future = handle.get_result_async()
    rclpy.spin_until_future_complete(node, result_future, timeout_sec=args.timeout)
    if result_future.result() is None:
        print(f'tap: no result within {args.timeout:g} s', file=sys.stderr)
        return 1
    result = result_future.result().result
    print(
        f'tap: tap_id {result.tap_id} '
        + ('succeeded' if result.success else f'failed: {result.message}')
    )
    return 0 if result.success else 1


if __name__ == '__main__':
    raise SystemExit(main())

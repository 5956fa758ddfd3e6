"""geometry_msgs <-> Frame (quaternion order x, y, z, w in ROS; w, x, y, z in the core)."""

from __future__ import annotations

import math

from geometry_msgs.msg import Pose, PoseStamped

from .transforms import Frame


def frame_to_pose(frame: Frame) -> Pose:
    pose = Pose()
    pose.position.x, pose.position.y, pose.position.z = (float(v) for v in frame.position)
    w, x, y, z = (float(v) for v in frame.quaternion)
    pose.orientation.w, pose.orientation.x, pose.orientation.y, pose.orientation.z = w, x, y, z
    return pose


def pose_to_frame(pose: Pose) -> Frame:
    """ValueError for a quaternion that is not unit length (or not finite)."""
    o = pose.orientation
    quaternion = [o.w, o.x, o.y, o.z]
    norm = math.sqrt(sum(v * v for v in quaternion))
    if not abs(norm - 1.0) <= 1e-3:
        raise ValueError(f'orientation quaternion is not unit length (norm {norm:.4f})')
    return Frame([pose.position.x, pose.position.y, pose.position.z], quaternion)


def pose_stamped(frame: Frame, stamp, frame_id: str) -> PoseStamped:
    msg = PoseStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.pose = frame_to_pose(frame)
    return msg


def frame_from_list(values, name: str) -> Frame:
    """A parameter [x, y, z, qw, qx, qy, qz] (metres) -> Frame; ValueError naming the parameter."""
    values = list(values)
    if len(values) != 7:
        raise ValueError(
            f'{name} needs 7 numbers [x, y, z (m), qw, qx, qy, qz], got {len(values)}'
        )
    try:
        return Frame(values[:3], values[3:])
    except ValueError as error:
        raise ValueError(f'{name}: {error}') from None

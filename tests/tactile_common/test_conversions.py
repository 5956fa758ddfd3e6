"""The conversions written once: stamps, yaw and tilt of quaternions, float32[] fields, tap
phases (the TapEvent numbers), message types by name, QoS matching."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
from tactile_common.conversions import (
    float32_array,
    ns_to_stamp,
    stamp_to_ns,
    stamp_to_s,
    yaw_and_tilt,
    yaw_of,
)


def quaternion(yaw, tilt=0.0):
    """Yaw about z after tilting about x."""
    cy, sy, ct, st = math.cos(yaw / 2), math.sin(yaw / 2), math.cos(tilt / 2), math.sin(tilt / 2)
    return SimpleNamespace(w=cy * ct, x=cy * st, y=sy * st, z=sy * ct)


@pytest.mark.parametrize('yaw', [-3.0, -1.5708, 0.0, 0.4, 3.0])
def test_yaw_and_tilt_of_quaternions(yaw):
    q = quaternion(yaw)
    got, tilt = yaw_and_tilt(q.w, q.x, q.y, q.z)
    assert got == pytest.approx(yaw, abs=1e-9) and tilt == pytest.approx(0.0, abs=1e-6)
    assert yaw_of(q) == pytest.approx(yaw, abs=1e-9)
    tilted = quaternion(yaw, 0.3)
    assert yaw_and_tilt(tilted.w, tilted.x, tilted.y, tilted.z)[1] == pytest.approx(0.3)
    # an unnormalised quaternion is the same rotation
    assert yaw_and_tilt(2 * q.w, 2 * q.x, 2 * q.y, 2 * q.z)[0] == pytest.approx(yaw, abs=1e-9)


@pytest.mark.parametrize('bad', [(0.0, 0.0, 0.0, 0.0), (math.nan, 0.0, 0.0, 1.0)])
def test_a_quaternion_without_rotation_is_refused(bad):
    with pytest.raises(ValueError, match='has no rotation'):
        yaw_and_tilt(*bad)


def test_stamps_round_trip():
    ns = 1_700_000_000_123_456_789
    stamp = ns_to_stamp(ns)
    assert (stamp.sec, stamp.nanosec) == (1_700_000_000, 123_456_789)
    assert stamp_to_ns(stamp) == ns
    assert stamp_to_s(stamp) == pytest.approx(1_700_000_000.123456789)


def test_float32_array_matches_the_values():
    values = np.arange(12, dtype=np.float64).reshape(6, 2) / 3
    packed = float32_array(values)
    assert packed.typecode == 'f' and len(packed) == 12
    np.testing.assert_array_equal(np.array(packed), values.ravel().astype(np.float32))


def test_tap_phases_are_the_tap_event_numbers():
    from tactile_common.tap_phase import TapPhase, phase_name

    from tactile_msgs.msg import TapEvent

    for phase in TapPhase:
        assert getattr(TapEvent, phase.name) == phase
    assert phase_name(1) == 'AT_DEPTH' and phase_name(7) == '7'


def test_types_by_name():
    from tactile_common.interfaces import TypeNameError, import_type

    from tactile_msgs.action import Tap
    from tactile_msgs.msg import TapEvent

    assert import_type('tactile_msgs/msg/TapEvent') is TapEvent
    assert import_type('tactile_msgs/TapEvent') is TapEvent
    assert import_type('tactile_msgs/action/Tap_Goal') is Tap.Goal
    with pytest.raises(TypeNameError, match='not a type name'):
        import_type('TapEvent')
    with pytest.raises(TypeNameError, match='invalid or not installed'):
        import_type('tactile_msgs/msg/NoSuch')


def test_matching_qos_takes_the_weakest_publisher():
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from tactile_common.qos import matching_qos

    def publisher(reliability, durability=DurabilityPolicy.VOLATILE):
        return SimpleNamespace(
            qos_profile=QoSProfile(depth=1, reliability=reliability, durability=durability)
        )

    reliable = publisher(ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)
    best_effort = publisher(ReliabilityPolicy.BEST_EFFORT)
    assert matching_qos([reliable], 5).reliability == ReliabilityPolicy.RELIABLE
    assert matching_qos([reliable], 5).durability == DurabilityPolicy.TRANSIENT_LOCAL
    both = matching_qos([reliable, best_effort], 5)
    assert both.reliability == ReliabilityPolicy.BEST_EFFORT
    assert both.durability == DurabilityPolicy.VOLATILE and both.depth == 5
    assert matching_qos([], 5).durability == DurabilityPolicy.VOLATILE
    assert matching_qos([], 5).reliability == ReliabilityPolicy.BEST_EFFORT

"""bridge_node and sim_controller parameters tell the truth: limits set at run time are the ones
the next goal is checked against; connection settings are read-only."""

import dataclasses
import math

import pytest
from isolation import domain
from param_truth import check_parameters, set_one


@pytest.fixture(autouse=True)
def _domain(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain(33)))


@pytest.fixture
def bridge(ros):
    from abb_rapid_bridge.bridge_node import BridgeNode
    from rclpy.parameter import Parameter

    # nothing listens on the port: the node runs, unconnected, which is all these checks need
    node = BridgeNode(context=ros.context, parameter_overrides=[Parameter('port', value=1)])
    yield node
    node.destroy_node()


def test_every_bridge_parameter_is_live_or_read_only(bridge):
    core = bridge.core
    tap = lambda name: lambda: getattr(bridge.tap_settings, name)  # noqa: E731
    live = {
        'workspace': ([-0.2, 0.2, -0.1, 0.1, 0.005, 0.1], lambda: list(core.limits.box)),
        'max_tilt': (0.02, lambda: core.limits.max_tilt),
        'yaw_limits': ([-1.6, 1.6], lambda: [core.limits.yaw_min, core.limits.yaw_max]),
        'max_speed': (0.04, lambda: core.limits.max_speed),
        'max_angular_speed': (1.2, lambda: core.limits.max_angular_speed),
        'default_speed': (0.015, lambda: core.default_speed),
        'angular_speed': (0.8, lambda: core.angular_speed),
        'motion_timeout_margin': (2.0, lambda: core.motion_timeout_margin),
        'surface_z': (0.012, tap('surface_z')),
        'clearance': (0.006, tap('clearance')),
        'max_depth': (0.0045, tap('max_depth')),
        'settle': (0.2, tap('settle')),
        'dwell': (0.3, tap('dwell')),
        'tap_speed': (0.008, tap('tap_speed')),
        'travel_speed': (0.018, tap('travel_speed')),
        'frame_id': ('plate', lambda: bridge.frame_id),
    }
    check_parameters(bridge, live)


def test_a_changed_limit_is_the_one_the_next_goal_is_checked_against(bridge):
    from abb_rapid_bridge.bridge_core import TapGoal
    from abb_rapid_bridge.safety import LimitViolation

    goal = TapGoal(x=0.28, y=0.0, theta=0.0, depth=0.004, approach_height=0.001)
    assert len(bridge.core.plan_tap(goal, bridge.tap_settings)) == 5
    assert set_one(bridge, 'workspace', [-0.2, 0.2, -0.1, 0.1, 0.005, 0.1]).successful
    with pytest.raises(LimitViolation, match=r'x = 280.0 mm is outside the workspace'):
        bridge.core.plan_tap(goal, bridge.tap_settings)
    # a slower speed limit than the tap's own speeds is refused with the reason; nothing changes
    refused = set_one(bridge, 'max_speed', 0.015)
    assert not refused.successful
    assert 'default_speed: speed 20.0 mm/s exceeds the limit 15.0 mm/s' in refused.reason
    assert bridge.get_parameter('max_speed').value == 0.05 and bridge.core.limits.max_speed == 0.05
    for name in ('travel_speed', 'default_speed'):
        assert set_one(bridge, name, 0.012).successful
    assert set_one(bridge, 'max_speed', 0.015).successful
    assert bridge.core.limits.max_speed == 0.015
    with pytest.raises(LimitViolation, match='exceeds the limit 15.0 mm/s'):
        bridge.core.limits.check_speed(0.02, bridge.core.angular_speed)
    # the deepest press allowed shrinks: a goal that fitted before is refused
    assert set_one(bridge, 'max_depth', 0.003).successful
    with pytest.raises(LimitViolation, match=r'tap depth 4.00 mm outside \[0, 3.00\] mm'):
        bridge.core.plan_tap(dataclasses.replace(goal, x=0.0), bridge.tap_settings)


def test_out_of_range_and_inconsistent_values_are_refused(bridge):
    assert 'out of range' in set_one(bridge, 'max_tilt', 2.0).reason
    assert 'xmin<xmax' in set_one(bridge, 'workspace', [0.3, -0.3, -0.1, 0.1, 0.0, 0.1]).reason
    assert 'two numbers' in set_one(bridge, 'yaw_limits', [0.1]).reason
    assert bridge.core.limits.max_tilt == pytest.approx(math.radians(2.0))


def test_every_sim_controller_parameter_is_live_or_read_only(ros):
    """frame_id, the idle rate and the faults take effect at once; a NACK fault set on the
    running controller answers the next command with ack 0."""
    from abb_rapid_bridge.client import Nack, RapidClient
    from abb_rapid_bridge.sim_controller_node import SimControllerNode
    from rclpy.parameter import Parameter

    node = SimControllerNode(context=ros.context, parameter_overrides=[Parameter('port', value=0)])
    try:
        faults = lambda: node.server.faults  # noqa: E731
        live = {
            'frame_id': ('plate', lambda: node.frame_id),
            'idle_rate': (2.0, lambda: 1e9 / node._idle_period_ns),
            'fault.refuse_connections': (0, lambda: faults().refuse_connections),
            'fault.drop_on_command': (0, lambda: faults().drop_on_command),
            'fault.reply_delay': (0.01, lambda: faults().reply_delay_s),
            'fault.nack_codes': ('9', lambda: ','.join(map(str, sorted(faults().nack_codes)))),
            'fault.garbage_codes': ('', lambda: ','.join(map(str, faults().garbage_codes))),
            'fault.short_reply_codes': (
                '',
                lambda: ','.join(map(str, faults().short_reply_codes)),
            ),
        }
        check_parameters(node, live)
        client = RapidClient('127.0.0.1', node.server.port, connect_timeout=2, reply_timeout=2)
        client.connect()
        try:
            with pytest.raises(Nack):
                client.get_pose()  # code 9, now NACKed
            assert set_one(node, 'fault.nack_codes', '').successful
            assert len(client.get_pose()) == 7  # x, y, z, qw, qx, qy, qz
        finally:
            client.close()
        refused = set_one(node, 'fault.garbage_codes', '2, 42')
        assert not refused.successful and "'42' is not a command code" in refused.reason
    finally:
        node.destroy_node()

"""declare(): ranges, read-only flags and descriptions in the ParameterDescriptor; live updates
validated, applied after the set, refused with the reason and the old value kept."""

import pytest
from isolation import domain


@pytest.fixture(autouse=True)
def _domain(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain(31)))


@pytest.fixture
def context():
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain(31))
    yield context
    context.try_shutdown()


def make_node(context, overrides=()):
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from tactile_common.node_support import declare, pending_value

    node = Node(
        'declare_test',
        context=context,
        parameter_overrides=[Parameter(k, value=v) for k, v in overrides],
    )
    node.applied = []

    def check_order(high):
        if high <= pending_value(node, 'low'):
            raise ValueError(f'high must exceed low ({pending_value(node, "low")})')

    node.low = declare(node, 'low', 0.0, 'lower bound', on_change=node.applied.append)
    node.high = declare(
        node,
        'high',
        1.0,
        'upper bound',
        value_range=(-10.0, 10.0),
        validate=check_order,
        on_change=node.applied.append,
    )
    node.count = declare(node, 'count', 3, 'a count', value_range=(1, 5))
    node.mode = declare(
        node, 'mode', 'a', 'a mode', choices=('a', 'b'), on_change=node.applied.append
    )
    return node


def set_one(node, name, value):
    from rclpy.parameter import Parameter

    return node.set_parameters([Parameter(name, value=value)])[0]


def test_descriptor_holds_range_read_only_and_description(context):
    node = make_node(context)
    try:
        high = node.describe_parameter('high')
        assert high.description == 'upper bound' and not high.read_only
        assert (
            high.floating_point_range[0].from_value,
            high.floating_point_range[0].to_value,
        ) == (
            -10.0,
            10.0,
        )
        count = node.describe_parameter('count')
        assert count.read_only and count.description.endswith('[read-only: fixed at start]')
        assert count.integer_range[0].to_value == 5
        assert node.describe_parameter('mode').additional_constraints == 'one of: a, b'
    finally:
        node.destroy_node()


def test_live_values_are_applied_refused_ones_keep_the_old_value(context):
    node = make_node(context)
    try:
        assert set_one(node, 'high', 4.0).successful
        assert node.applied == [4.0] and node.get_parameter('high').value == 4.0
        out_of_range = set_one(node, 'high', 20.0)
        assert not out_of_range.successful and 'out of range' in out_of_range.reason
        refused = set_one(node, 'high', -1.0)
        assert not refused.successful
        assert refused.reason == 'high: high must exceed low (0.0) (kept the old value)'
        assert node.get_parameter('high').value == 4.0 and node.applied == [4.0]
        choice = set_one(node, 'mode', 'c')
        assert not choice.successful and 'must be one of a, b' in choice.reason
        read_only = set_one(node, 'count', 4)
        assert not read_only.successful and 'read-only' in read_only.reason
        assert node.get_parameter('count').value == 3
        wrong_type = set_one(node, 'high', 'five')
        assert not wrong_type.successful and node.get_parameter('high').value == 4.0
    finally:
        node.destroy_node()


def test_atomic_sets_are_checked_against_each_other(context):
    from rclpy.parameter import Parameter

    node = make_node(context)
    try:
        # raising low above the current high alone passes its own check; with high it does not
        both = node.set_parameters_atomically(
            [Parameter('low', value=5.0), Parameter('high', value=2.0)]
        )
        assert not both.successful and 'high must exceed low (5.0)' in both.reason
        assert node.get_parameter('low').value == 0.0 and node.applied == []
        ok = node.set_parameters_atomically(
            [Parameter('low', value=5.0), Parameter('high', value=6.0)]
        )
        assert ok.successful and node.applied == [5.0, 6.0]
    finally:
        node.destroy_node()


@pytest.mark.parametrize(
    'overrides,message',
    [
        ([('high', 50.0)], 'parameter high: .*out of range'),
        ([('low', 2.0)], 'parameter high: high must exceed low'),
        ([('mode', 'z')], 'parameter mode: must be one of a, b'),
        ([('count', 'three')], 'parameter count'),
    ],
)
def test_a_bad_start_value_raises_value_error_with_the_reason(context, overrides, message):
    with pytest.raises(ValueError, match=message):
        make_node(context, overrides)


def test_settable_without_on_change_is_a_programming_error(context):
    from rclpy.node import Node
    from tactile_common.node_support import declare

    node = Node('declare_misuse', context=context)
    try:
        with pytest.raises(ValueError, match='nothing applies it'):
            declare(node, 'x', 1.0, 'x', read_only=False)
    finally:
        node.destroy_node()


def test_an_on_change_that_fails_is_logged_and_the_node_keeps_running(context):
    from rclpy.node import Node
    from tactile_common.node_support import declare

    node = Node('declare_failing_apply', context=context)
    try:

        def broken(_value):
            raise RuntimeError('bug')

        declare(node, 'x', 1.0, 'x', on_change=broken)
        assert set_one(node, 'x', 2.0).successful
        assert set_one(node, 'x', 3.0).successful  # still answering
    finally:
        node.destroy_node()

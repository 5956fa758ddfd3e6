"""Checks that a node's parameters tell the truth (a plain module shared by the node tests).

Every parameter is either live (registered with an on_change by tactile_common's declare(), and
a set value is what the node then uses) or read-only (a set is refused and the value stays).
"""

from rclpy.parameter import Parameter

#: Declared by rclpy itself for every node (the clock source; rclpy applies it live).
RCLPY_OWN = {'use_sim_time'}


def other_value(value):
    """A different value of the same type, to try on a read-only parameter."""
    if isinstance(value, bool):
        return not value
    if isinstance(value, int):
        return value + 1
    if isinstance(value, float):
        return value + 1.0 if value == value else 1.0
    if isinstance(value, str):
        return value + '_changed'
    values = list(value)
    if values and isinstance(values[0], str):
        return values + ['changed']
    return [other_value(v) for v in values] if values else [1.0]


def set_one(node, name, value):
    return node.set_parameters([Parameter(name, value=value)])[0]


def check_parameters(node, live: dict) -> None:
    """``live``: name -> (new value, callable giving the value the node now uses).

    Asserts that exactly the ``live`` parameters are settable, that each set value is in force,
    and that every other parameter refuses a set with a read-only reason and keeps its value.
    """
    names = set(node._parameters) - RCLPY_OWN
    registered = node._tactile_parameters.entries
    settable = {n for n in names if not node.describe_parameter(n).read_only}
    assert settable == set(live), f'settable {sorted(settable)} != live {sorted(live)}'
    for name in sorted(settable):
        assert registered[name].on_change is not None, f'{name} is settable but never applied'
    for name in sorted(names - settable):
        before = node.get_parameter(name).value
        result = set_one(node, name, other_value(before))
        assert not result.successful and 'read-only' in result.reason, (name, result.reason)
        assert repr(node.get_parameter(name).value) == repr(before), name  # NaN equals itself
    for name, (value, in_force) in live.items():
        result = set_one(node, name, value)
        assert result.successful, (name, result.reason)
        assert node.get_parameter(name).value == value
        assert in_force() == value, f'{name}: set {value!r}, node uses {in_force()!r}'

"""Helpers every node uses: the entry point, parameter declaration, status messages."""

from __future__ import annotations

import sys
from contextlib import contextmanager
from dataclasses import dataclass, field

import rclpy
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import uninstall_signal_handlers

LEVELS = {
    'ok': DiagnosticStatus.OK,
    'warn': DiagnosticStatus.WARN,
    'error': DiagnosticStatus.ERROR,
    'stale': DiagnosticStatus.STALE,
}


def spin_node(node_factory, args=None, executor_factory=None) -> int:
    """Run one node until Ctrl-C or SIGTERM, then tear down cleanly.

    ``executor_factory`` makes the executor (default: rclpy's single-threaded
    one), for nodes whose callbacks must run in parallel.

    Clean teardown matters: a process killed without it leaks Fast DDS
    shared-memory segments in /dev/shm. A node whose parameters are invalid
    raises ValueError in its constructor; that ends the process with code 2
    and the reason on stderr.
    """
    rclpy.init(args=args)
    node = None
    executor = executor_factory() if executor_factory else SingleThreadedExecutor()
    try:
        try:
            node = node_factory()
        except ValueError as error:
            print(f'error: {error}', file=sys.stderr, flush=True)
            return 2
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        # A callback that was running when SIGINT shut the context down fails
        # with "context is invalid"; that is the shutdown, not a bug.
        if rclpy.ok():
            raise
    finally:
        stop_signal_thread()
        executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


#: The exit code of a command line tool stopped by Ctrl-C or SIGTERM.
INTERRUPTED_EXIT = 130


@contextmanager
def shutdown_as_interrupt(context=None):
    """Inside this block, what Ctrl-C or SIGTERM does to a ROS call is a KeyboardInterrupt.

    rclpy's signal handler raises nothing: it shuts the context down, and the wait under way
    ends in ExternalShutdownException (spinning), RCLError (an action client's wait for its
    server) or another failure of a call on the shut context, or returns early. Here each of
    those is a KeyboardInterrupt, and so is leaving the block with the context shut; a failure
    while the context is up propagates as it is. ``context``: rclpy's default when None. Also
    a decorator (``@shutdown_as_interrupt()``).
    """
    try:
        yield
    except KeyboardInterrupt:
        raise
    except Exception as error:
        if rclpy.ok(context=context):
            raise
        raise KeyboardInterrupt from error
    if not rclpy.ok(context=context):
        raise KeyboardInterrupt


@contextmanager
def cli_node(node, args=None):
    """rclpy and one node for a command line tool, torn down cleanly however it ends.

    ``node``: the node's name, or a callable making the node. Ctrl-C or SIGTERM inside the block
    comes out of it as KeyboardInterrupt (``shutdown_as_interrupt``): the tool catches that,
    says what was kept and returns ``INTERRUPTED_EXIT``, with no traceback.
    """
    rclpy.init(args=args)
    made = None
    try:
        made = Node(node) if isinstance(node, str) else node()
        with shutdown_as_interrupt():
            yield made
    finally:
        stop_signal_thread()
        if made is not None:
            made.destroy_node()
        rclpy.try_shutdown()


def stop_signal_thread() -> None:
    """Stop rclpy's signal-handling thread; call it before destroying an executor after Ctrl-C.

    On SIGINT or SIGTERM that thread triggers every executor's wake-up guard
    condition, without a lock. An executor destroyed while the thread is
    still triggering its guard condition crashes the process (SIGSEGV in
    rcl_trigger_guard_condition; a few Ctrl-C in a hundred for the
    recorder here). Uninstalling rclpy's handlers joins the thread, so the
    teardown that follows is safe. A second Ctrl-C meanwhile is a plain
    KeyboardInterrupt.
    """
    uninstall_signal_handlers()


def declare(
    node,
    name: str,
    default,
    description: str,
    read_only: bool | None = None,
    *,
    value_range: tuple | None = None,
    choices: tuple | None = None,
    validate=None,
    on_change=None,
):
    """Declare a parameter whose ParameterDescriptor tells the truth; return its value.

    A parameter either takes effect when set at run time (``on_change(value)`` applies it,
    after rclpy has checked type and range and ``validate(value)`` has not raised ValueError)
    or is read-only, so ``ros2 param set`` is refused. Without ``on_change`` it is read-only.

    - ``value_range``: (low, high) or (low, high, step), inclusive; a FloatingPointRange or
      IntegerRange by the default's type, enforced by rclpy at start and on every set.
    - ``choices``: the allowed values (listed in additional_constraints).
    - ``validate(value)``: raise ValueError with the reason to refuse a value; also applied to
      the value the node starts with. Inside it, ``pending_value(node, other)`` gives another
      parameter's value as it will be if the set succeeds (for checks across parameters).

    A refused set keeps the old value and answers with the reason (SetParametersResult); a
    refused start value raises ValueError with the reason (``spin_node`` exits 2).
    """
    if read_only is None:
        read_only = on_change is None
    if read_only and on_change is not None:
        raise ValueError(f'parameter {name}: a read-only parameter cannot have on_change')
    if not read_only and on_change is None:
        raise ValueError(f'parameter {name}: settable but nothing applies it (give on_change)')
    descriptor = ParameterDescriptor(
        description=description + (' [read-only: fixed at start]' if read_only else ''),
        read_only=read_only,
    )
    if value_range is not None:
        low, high, step = (*value_range, 0)[:3]
        if isinstance(default, bool) or not isinstance(default, int | float):
            raise ValueError(f'parameter {name}: value_range needs a numeric default')
        if isinstance(default, int):
            descriptor.integer_range = [
                IntegerRange(from_value=int(low), to_value=int(high), step=int(step))
            ]
        else:
            descriptor.floating_point_range = [
                FloatingPointRange(from_value=float(low), to_value=float(high), step=float(step))
            ]
    checks = [validate] if validate else []
    if choices is not None:
        choices = tuple(choices)
        descriptor.additional_constraints = 'one of: ' + ', '.join(str(c) for c in choices)

        def check_choice(value):
            if value not in choices:
                raise ValueError(f'must be one of {", ".join(map(str, choices))}, got {value!r}')

        checks.insert(0, check_choice)
    registry = _registry(node)
    try:
        value = node.declare_parameter(name, default, descriptor).value
    except ParameterException as error:  # wrong type or out of range at start
        raise ValueError(f'parameter {name}: {error}') from error
    registry.entries[name] = _Entry(checks, on_change)
    try:
        for check in checks:
            check(value)
    except ValueError as error:
        raise ValueError(f'parameter {name}: {error}') from error
    return value


def pending_value(node, name: str):
    """A parameter's value as it will be if the set being validated succeeds."""
    pending = _registry(node).pending
    return pending[name] if name in pending else node.get_parameter(name).value


@dataclass
class _Entry:
    checks: list
    on_change: object


@dataclass
class _Registry:
    entries: dict = field(default_factory=dict)
    pending: dict = field(default_factory=dict)


def _registry(node) -> _Registry:
    """The node's live-parameter registry; its set callbacks are added with it."""
    registry = getattr(node, '_tactile_parameters', None)
    if registry is None:
        registry = _Registry()
        node._tactile_parameters = registry

        def check(parameters):
            registry.pending = {p.name: p.value for p in parameters}
            try:
                for parameter in parameters:
                    entry = registry.entries.get(parameter.name)
                    for rule in entry.checks if entry else ():
                        rule(parameter.value)
            except ValueError as error:
                return SetParametersResult(
                    successful=False, reason=f'{parameter.name}: {error} (kept the old value)'
                )
            finally:
                registry.pending = {}
            return SetParametersResult(successful=True)

        def apply(parameters):
            for parameter in parameters:
                entry = registry.entries.get(parameter.name)
                if entry and entry.on_change:
                    try:
                        entry.on_change(parameter.value)
                    except Exception as error:  # a bug in a node must not kill it mid-run
                        node.get_logger().error(
                            f'parameter {parameter.name}: applying {parameter.value!r} failed: '
                            f'{error!r} (validate should have refused it)'
                        )

        node.add_on_set_parameters_callback(check)
        node.add_post_set_parameters_callback(apply)
    return registry


def status_message(name: str, level: str, message: str, values: dict) -> DiagnosticStatus:
    """A diagnostic_msgs/DiagnosticStatus for a node's ~/status topic."""
    return DiagnosticStatus(
        level=LEVELS[level],
        name=name,
        message=message,
        hardware_id='',
        values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()],
    )

"""Helpers every node uses: the entry point, parameter declaration, status messages."""

from __future__ import annotations

import sys

import rclpy
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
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


def declare(node, name: str, default, description: str, read_only: bool = False):
    """Declare a parameter with a description and return its current value."""
    descriptor = ParameterDescriptor(description=description, read_only=read_only)
    return node.declare_parameter(name, default, descriptor).value


def status_message(name: str, level: str, message: str, values: dict) -> DiagnosticStatus:
    """A diagnostic_msgs/DiagnosticStatus for a node's ~/status topic."""
    return DiagnosticStatus(
        level=LEVELS[level],
        name=name,
        message=message,
        hardware_id='',
        values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()],
    )

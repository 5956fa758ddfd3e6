"""spin_node's teardown after Ctrl-C: rclpy's signal thread is stopped before the executor goes.

rclpy's signal thread triggers executors' guard conditions without a lock;
destroying an executor while it may still do so crashed the recorder a few
times in a hundred Ctrl-C (SIGSEGV in rcl_trigger_guard_condition). The race
itself cannot be forced from a test, so this pins the order that avoids it.
"""

import subprocess
import sys
import textwrap

CHILD = textwrap.dedent('''
    import sys
    from rclpy.signals import SignalHandlerOptions, get_current_signal_handlers_options
    from tactile_common.node_support import spin_node

    seen = {}

    class InterruptedExecutor:
        def add_node(self, node):
            seen['handlers_while_spinning'] = get_current_signal_handlers_options()

        def spin(self):
            raise KeyboardInterrupt

        def shutdown(self):
            seen['handlers_at_executor_shutdown'] = get_current_signal_handlers_options()

    class FakeNode:
        def destroy_node(self):
            seen['node_destroyed'] = True

    code = spin_node(FakeNode, ['child'], executor_factory=InterruptedExecutor)
    print(code, seen['handlers_while_spinning'] == SignalHandlerOptions.ALL,
          seen['handlers_at_executor_shutdown'] == SignalHandlerOptions.NO,
          seen.get('node_destroyed')) ''')


def test_ctrl_c_stops_the_signal_thread_before_the_executor_is_shut_down():
    # A child process: spin_node initialises rclpy's default context and its process-wide handlers.
    result = subprocess.run(
        [sys.executable, '-c', CHILD], capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ['0', 'True', 'True', 'True'], result.stdout + result.stderr

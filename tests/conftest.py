"""Shared fixtures: a private rclpy context and executor per test.

Tests never use the global context, so nodes of one test cannot see
another's, and teardown order is the one that leaves no shared memory behind:
executor.shutdown(), thread.join(), node.destroy_node(), context.shutdown().
"""

import os
import threading
import time

import isolation
import pytest

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')


def pytest_configure(config):
    """Claim a domain-ID slot for this run (see isolation) before any test module picks its IDs."""
    if isolation.SLOT_VARIABLE not in os.environ:
        os.environ[isolation.SLOT_VARIABLE] = str(isolation.claim_slot())


class RosHarness:
    """A private context with a spinning SingleThreadedExecutor."""

    def __init__(self):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=int(os.environ.get('ROS_DOMAIN_ID', '0')))
        self.executor = SingleThreadedExecutor(context=self.context)
        self.nodes = []
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        from rclpy.executors import ExternalShutdownException

        try:
            self.executor.spin()
        except (ExternalShutdownException, Exception):
            pass

    def add(self, node):
        """Spin ``node`` (created with ``context=harness.context``) until teardown."""
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def node(self, name, **kwargs):
        import rclpy.node

        return self.add(rclpy.node.Node(name, context=self.context, **kwargs))

    @staticmethod
    def wait_for(predicate, timeout=10.0, period=0.02):
        """Poll ``predicate`` until it is truthy; return its value or raise TimeoutError."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            value = predicate()
            if value:
                return value
            time.sleep(period)
        raise TimeoutError(f'condition not met within {timeout} s')

    def close(self):
        self.executor.shutdown()
        self._thread.join(timeout=10)
        for node in self.nodes:
            node.destroy_node()
        self.context.try_shutdown()


@pytest.fixture
def ros():
    """A private rclpy context with an executor spinning in a thread."""
    harness = RosHarness()
    try:
        yield harness
    finally:
        harness.close()


@pytest.fixture(scope='session')
def tiny_models():
    """One small MDN and NN of position, trained once for the file, predictor and loop tests."""
    from mdn_perception.training import TrainConfig, train_model
    from mdn_problems import ambiguous_problem

    x, y = ambiguous_problem(inputs=6)
    small = dict(hidden_layers=1, units=16, epochs=5, patience=5, l2=0.1, seed=3)
    mdn, _ = train_model(TrainConfig(kind='mdn', components=3, **small), x, y, 'position', False)
    nn_model, _ = train_model(TrainConfig(kind='nn', **small), x, y, 'position', False)
    return {'mdn': mdn, 'nn': nn_model, 'x': x, 'y': y}

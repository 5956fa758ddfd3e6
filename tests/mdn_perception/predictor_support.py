"""What the predictor's tests share: tiny models on disk, broken copies, a running-node harness."""

import copy

import numpy as np
from mdn_perception.model_file import save_model
from mdn_perception.training import TrainConfig, train_model

N_VALUES = 254


def train_tiny_models(directory, seed: int = 0) -> dict:
    """Tiny position (MDN), orientation (wrap-aware MDN) and curvature (NN) models of 254
    inputs, saved to ``directory``; returns them with their training inputs under 'x'."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(200, N_VALUES)).astype(np.float32)
    tiny = dict(hidden_layers=1, units=8, epochs=2, components=3)
    models = {'x': x}
    for quantity, kind, mode, y in (
        ('position', 'mdn', 'linear', x[:, 0] * 5.0),
        ('orientation', 'mdn', 'wrap', x[:, 1] * 40.0),
        ('curvature', 'nn', 'linear', x[:, 2] * 0.1 + 0.5),
    ):
        config = TrainConfig(kind=kind, orientation_mode=mode, **tiny)
        model, _ = train_model(config, x, y, quantity, progress=False)
        save_model(model, directory / f'{quantity}.pt')
        models[quantity] = model
    return models


#: (head, value, the refusal's reason): outputs ``broken`` plants and the predictor must refuse.
BROKEN_OUTPUTS = (
    ('means', float('inf'), 'non_finite_output'),
    ('means', float('nan'), 'non_finite_output'),
    ('sigmas', float('inf'), 'non_finite_output'),
    ('logits', float('nan'), 'non_finite_output'),
    ('means', 1e6, 'absurd_output'),
)


def broken(model, head, value):
    """A copy of ``model`` whose ``head`` output layer's bias is ``value``."""
    other = copy.deepcopy(model)
    getattr(other.network, head).bias.data[:] = value
    other.weights_changed()
    return other


class Harness:
    """A PredictorNode in the test's private context, and a peer that taps and listens."""

    def __init__(self, ros, **params):
        from diagnostic_msgs.msg import DiagnosticStatus
        from mdn_perception.predictor_node import PredictorNode
        from rclpy.parameter import Parameter
        from tactile_common.qos import EVENT_QOS, STATUS_QOS

        from tactile_common import topics
        from tactile_msgs.msg import TactilePrediction, TapObservation

        overrides = [Parameter(k, value=v) for k, v in {'status_period_s': 0.2, **params}.items()]
        self.ros = ros
        self.node = ros.add(PredictorNode(context=ros.context, parameter_overrides=overrides))
        self.peer = ros.node('predictor_test_peer')
        self.predictions, self.status = [], []
        self.pub = self.peer.create_publisher(TapObservation, topics.TAP_OBSERVATION, EVENT_QOS)
        self.peer.create_subscription(
            TactilePrediction, topics.PREDICTION, self.predictions.append, EVENT_QOS
        )
        self.peer.create_subscription(
            DiagnosticStatus, '/predictor/status', self.status.append, STATUS_QOS
        )
        ros.wait_for(lambda: self.pub.get_subscription_count() and self.status)
        self.TapObservation = TapObservation

    def tap(self, tap_id, displacement, n_markers=None):
        """Publish one TapObservation (n_markers: half the values unless given)."""
        values = np.asarray(displacement, dtype=np.float32)
        markers = len(values) // 2 if n_markers is None else n_markers
        msg = self.TapObservation(tap_id=tap_id, n_markers=markers)
        msg.header.stamp.sec = 100 + tap_id
        msg.header.stamp.nanosec = 7
        msg.displacement = values.tolist()
        self.pub.publish(msg)

    def latest_status(self):
        return {kv.key: kv.value for kv in self.status[-1].values}

    def wait_status(self, predicate, timeout=10.0):
        """Wait until the latest ~/status values satisfy ``predicate``; return them."""
        seen = len(self.status)

        def fresh():
            return len(self.status) > seen and predicate(self.latest_status())

        self.ros.wait_for(fresh, timeout=timeout)
        return self.latest_status()

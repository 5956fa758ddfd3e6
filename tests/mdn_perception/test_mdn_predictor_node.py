"""predictor node in a private rclpy context: taps in, SI predictions and status out."""

import math

import numpy as np
import pytest
from isolation import domain
from mdn_perception.model_file import save_model
from mdn_perception.predictor_core import PredictorCore
from mdn_perception.training import TrainConfig, train_model

N_VALUES = 254


@pytest.fixture(autouse=True)
def _domain(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain(47)))


@pytest.fixture(scope='module')
def model_dir(tmp_path_factory):
    """Tiny position (MDN), orientation (wrap-aware MDN) and curvature (NN) models."""
    directory = tmp_path_factory.mktemp('models')
    rng = np.random.default_rng(0)
    x = rng.normal(size=(200, N_VALUES)).astype(np.float32)
    tiny = dict(hidden_layers=1, units=8, epochs=2, components=3)
    for quantity, kind, mode, y in (
        ('position', 'mdn', 'linear', x[:, 0] * 5.0),
        ('orientation', 'mdn', 'wrap', x[:, 1] * 40.0),
        ('curvature', 'nn', 'linear', x[:, 2] * 0.1 + 0.5),
    ):
        config = TrainConfig(kind=kind, orientation_mode=mode, **tiny)
        model, _ = train_model(config, x, y, quantity, progress=False)
        save_model(model, directory / f'{quantity}.pt')
    return directory


class Harness:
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

    def tap(self, tap_id, displacement):
        msg = self.TapObservation(tap_id=tap_id, n_markers=len(displacement) // 2)
        msg.header.stamp.sec = 100 + tap_id
        msg.header.stamp.nanosec = 7
        msg.displacement = np.asarray(displacement, dtype=np.float32).tolist()
        self.pub.publish(msg)

    def latest_status(self):
        return {kv.key: kv.value for kv in self.status[-1].values}


def test_predictions_carry_stamp_tap_id_and_si_estimates(ros, model_dir):
    harness = Harness(ros, models=str(model_dir))
    x = np.random.default_rng(1).normal(size=N_VALUES).astype(np.float32)
    harness.tap(5, x)
    ros.wait_for(lambda: harness.predictions)
    prediction = harness.predictions[0]
    assert prediction.tap_id == 5
    assert (prediction.header.stamp.sec, prediction.header.stamp.nanosec) == (105, 7)
    assert 'position.pt@' in prediction.model_id
    by_name = {e.name: e for e in prediction.estimates}
    assert [e.name for e in prediction.estimates] == ['position', 'orientation', 'curvature']
    assert {n: e.unit for n, e in by_name.items()} == {
        'position': 'm',
        'orientation': 'rad',
        'curvature': 'lroc',
    }
    # The same numbers as the core in the paper's units, converted to SI.
    mixtures = PredictorCore.from_paths(str(model_dir)).predict(x)
    position, orientation = mixtures['position'], mixtures['orientation']
    assert by_name['position'].mode == pytest.approx(position.mode()[0] * 1e-3)
    assert by_name['position'].std == pytest.approx(position.std()[0] * 1e-3)
    assert by_name['position'].entropy == pytest.approx(position.entropy()[0] + math.log(1e-3))
    np.testing.assert_allclose(by_name['position'].mixture.means, position.means[0] * 1e-3)
    assert by_name['orientation'].mean == pytest.approx(math.radians(orientation.mean()[0]))
    assert abs(by_name['orientation'].mean) <= math.pi / 2
    assert len(by_name['curvature'].mixture.weights) == 1
    assert len(by_name['position'].mixture.weights) == 3
    assert harness.node.get_parameter('models').value == str(model_dir)


def test_bad_taps_are_rejected_counted_and_the_node_keeps_going(ros, model_dir):
    harness = Harness(ros, models=str(model_dir))
    good = np.zeros(N_VALUES, dtype=np.float32)
    harness.tap(1, good[:200])
    nan = good.copy()
    nan[3] = np.nan
    harness.tap(2, nan)
    inf = good.copy()
    inf[0] = np.inf
    harness.tap(3, inf)
    harness.tap(4, good)
    ros.wait_for(lambda: harness.predictions)

    def counted():
        values = harness.latest_status()
        return values.get('rejected.total') == '3' and values.get('accepted.taps') == '1'

    ros.wait_for(counted)
    values = harness.latest_status()
    assert values['rejected.wrong_length'] == '1'
    assert values['rejected.not_finite'] == '2'
    assert [p.tap_id for p in harness.predictions] == [4]


def test_missing_or_mismatched_models_stop_the_node_at_start(ros, model_dir, tmp_path):
    from mdn_perception.predictor_node import PredictorNode
    from rclpy.parameter import Parameter

    def start(models):
        return PredictorNode(
            context=ros.context, parameter_overrides=[Parameter('models', value=models)]
        )

    with pytest.raises(ValueError, match='missing'):
        start(str(tmp_path / 'nowhere.pt'))
    with pytest.raises(ValueError, match='holds no'):
        start(str(tmp_path))
    both = f'{model_dir}/position.pt,{model_dir}/position.pt'
    with pytest.raises(ValueError, match='two models of position'):
        start(both)
    (tmp_path / 'broken.pt').write_bytes(b'MDN-PERCEPTION-MODEL\n{')
    with pytest.raises(ValueError, match='truncated'):
        start(str(tmp_path / 'broken.pt'))

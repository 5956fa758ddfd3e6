import math

import numpy as np
import pytest
from isolation import domain
from mdn_perception.predictor_core import PredictorCore
from predictor_support import N_VALUES, Harness


@pytest.fixture(autouse=True)
def _domain(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain(47)))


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


def test_broken_or_mismatched_models_stop_the_node_at_start(ros, model_dir, tmp_path):
    from mdn_perception.predictor_node import PredictorNode
    from rclpy.parameter import Parameter

    def start(models):
        return PredictorNode(
            context=ros.context, parameter_overrides=[Parameter('models', value=models)]
        )

    both = f'{model_dir}/position.pt,{model_dir}/position.pt'
    with pytest.raises(ValueError, match='two models of position'):
        start(both)
    (tmp_path / 'broken.pt').write_bytes(b'MDN-PERCEPTION-MODEL\n{')
    with pytest.raises(ValueError, match='truncated'):
        start(str(tmp_path / 'broken.pt'))

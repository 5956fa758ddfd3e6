"""The loop takes each quantity's period from the models (an edge's orientation: 360 deg),
falling back to the 180 deg of a ridge (ROS-free)."""

from dataclasses import replace

import numpy as np
from mdn_perception.mixture import Mixture
from sequential_decision.ambiguity import AmbiguityMap
from sequential_decision.fusion import on_episode_circle
from sequential_decision.policies import fuse
from test_decision_policies import ridge_map, tap


def edge_tap(orientation, dtheta=0.0):
    """A tap whose orientation mixture has the period 360 (an edge's label)."""
    record = tap(0.0, 0.0, dtheta=dtheta)
    mixture = Mixture([[1.0]], [[orientation]], [[3.0]], period=360.0)
    return replace(record, mixtures={**record.mixtures, 'orientation': mixture})


def test_taps_of_a_360_degree_label_fuse_on_its_circle():
    # 170 and -170 deg are 20 deg apart across +/-180: fused about 180, not folded to 0.
    fusion = fuse([edge_tap(170.0), edge_tap(-170.0)])
    posterior = fusion.posteriors['orientation']
    assert posterior.period == 360.0 and posterior.span == 360.0
    estimate = posterior.estimate(full=False)
    assert abs(abs(estimate.mean) - 180.0) < 1.0
    # On the default 180 deg circle the same means would be 10 deg apart, near 90.
    ridge = fuse([tap(0.0, 85.0), tap(0.0, -85.0)]).posteriors['orientation']
    assert ridge.period == 180.0


def test_models_without_a_declared_period_keep_the_ridge_circle():
    linear = Mixture([[1.0]], [[30.0]], [[2.0]])  # a linear orientation model's output
    assert on_episode_circle('orientation', linear).period == 180.0
    assert on_episode_circle('orientation', linear, 360.0).period == 360.0
    assert on_episode_circle('position', linear).period is None


def test_the_map_records_the_models_periods(tmp_path):
    path = tmp_path / 'ambiguity.json'
    ridge_map().save(path)
    assert AmbiguityMap.load(path).periods == {'position': None, 'orientation': 180.0}
    data = path.read_text().replace('"periods": {"position": null, "orientation": 180.0}, ', '')
    path.write_text(data)  # a map from before periods were recorded: the defaults
    assert AmbiguityMap.load(path).periods['orientation'] == 180.0


def test_a_prediction_takes_the_period_it_is_given():
    from sequential_decision.prediction_check import prediction_mixtures
    from test_prediction_check import estimate

    estimates = [estimate('orientation', 'rad', [1.0], [3.0], [0.05])]
    assert prediction_mixtures(estimates)['orientation'].period == 180.0
    edge = prediction_mixtures(estimates, periods={'orientation': 360.0})['orientation']
    assert edge.period == 360.0 and np.isclose(edge.means[0, 0], np.degrees(3.0))

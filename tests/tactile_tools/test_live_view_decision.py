"""live_view_core's decision display: the outcome, every posterior component, and a flat call
that places no crest."""

import pytest
from tactile_tools.plate_geometry import load_plate_geometry
from test_live_view_core import entities, observation, prediction

from tactile_msgs.msg import Decision
from tactile_tools import live_view_core as core


@pytest.fixture(scope='module')
def plate():
    return load_plate_geometry()


def test_a_decision_shows_its_outcome_and_every_component_in_the_paper_units():
    msg = Decision(tap_ids=[3, 4], estimates=prediction().estimates, accepted=True)
    decision = core.decision_dict(msg)
    assert decision['outcome'] == 'localised'
    position = decision['estimates'][0]
    assert position['mixture']['weights'] == pytest.approx([0.7, 0.3])
    assert position['mixture']['means'] == pytest.approx([2.0, -4.0])  # mm
    assert position['mixture']['sigmas'] == pytest.approx([0.5, 1.0])
    gave_up = core.decision_dict(Decision(accepted=False, outcome=Decision.OUTCOME_GAVE_UP))
    assert gave_up['outcome'] == 'gave_up' and gave_up['estimates'] == []
    with pytest.raises(core.ViewInputError) as error:
        core.decision_dict(Decision(outcome=7))
    assert error.value.reason == 'unknown_outcome'


def test_a_flat_call_clears_the_crest_and_ends_the_episode(plate):
    model = core.SceneModel(plate)
    model.on_tap(observation(1, 0.001))
    model.on_prediction(prediction(tap_id=1))
    assert 'estimated_crest' in entities(model)
    curvature = [e for e in prediction().estimates if e.name == 'curvature']
    flat = Decision(tap_ids=[1], estimates=curvature, accepted=True, outcome=Decision.OUTCOME_FLAT)
    assert core.decision_dict(flat)['outcome'] == 'flat'
    model.on_decision(flat)
    assert 'estimated_crest' not in entities(model)
    model.on_tap(observation(2, 0.002))
    assert len(entities(model)['taps']['spheres']) == 1  # a new episode

"""decision_node in a private rclpy context, with a fake bridge and a fake predictor
(decision_support.FakeRig)."""

import math

import pytest
from decision_support import SCENE, make_rig, start
from isolation import domain
from rclpy.parameter import Parameter


@pytest.fixture(autouse=True)
def _domain(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain(46)))


@pytest.fixture
def rig(ros):
    return lambda **params: make_rig(ros, **params)


def test_an_episode_ends_in_one_decision_with_si_estimates(ros, rig):
    fake = rig()
    response = start(ros, fake)
    assert response.accepted and len(response.start_x) == 1
    ros.wait_for(lambda: fake.decisions, timeout=20)
    decision = fake.decisions[0]
    assert decision.accepted and 'episode 1 (fused)' in decision.reason  # the default
    assert list(decision.tap_ids) == [1]
    truth = fake.plate.label(response.start_x[0], response.start_theta[0])
    estimates = {e.name: e for e in decision.estimates}
    assert estimates['position'].unit == 'm'
    # The fused posterior's mode lies on its grid (0.1 mm, 0.25 deg): within half a step.
    assert estimates['position'].mode == pytest.approx(truth.position_mm * 1e-3, abs=5.1e-5)
    assert estimates['orientation'].mode == pytest.approx(
        math.radians(truth.orientation_deg), abs=math.radians(0.126)
    )
    goal = fake.goals[0]
    assert (goal.x, goal.theta) == pytest.approx((response.start_x[0], response.start_theta[0]))
    assert goal.depth == pytest.approx(0.004) and goal.approach_height == pytest.approx(0.001)
    # The same node goes on: a give-up after an acceptance (logged at another severity).
    fake.mode = 'aliased'
    fake.decision.set_parameters([Parameter('max_taps', value=1)])
    start(ros, fake)
    ros.wait_for(lambda: len(fake.decisions) == 2, timeout=20)
    assert not fake.decisions[1].accepted and 'episode 2' in fake.decisions[1].reason


def test_aliased_taps_are_retapped_inside_the_block_then_given_up(ros, rig):
    fake = rig(max_taps=3)
    fake.mode = 'aliased'
    response = start(ros, fake)
    ros.wait_for(lambda: fake.decisions, timeout=30)
    decision = fake.decisions[0]
    assert not decision.accepted and 'gave up after 3 tap(s)' in decision.reason
    assert len(fake.goals) == 3 and list(decision.tap_ids) == [1, 2, 3]
    from sequential_decision.policies import PolicySettings

    start_x = response.start_x[0]
    region = PolicySettings().region_mm * 1e-3  # the default re-tap region
    low, high = fake.plate.block(fake.plate.stimulus_at(start_x))
    for goal in fake.goals:
        assert low <= goal.x <= high and abs(goal.x - start_x) <= region + 1e-9
        assert abs(goal.theta) <= math.pi / 2


def test_parameters_take_effect_at_once_and_bad_ones_are_refused(ros, rig):
    from sequential_decision.policies import PolicySettings

    fake = rig()
    node = fake.decision
    assert node.set_parameters([Parameter('max_taps', value=1)])[0].successful
    assert node.get_parameter('max_taps').value == 1
    refused = node.set_parameters([Parameter('policy', value='greedy')])[0]
    assert not refused.successful and 'policy' in refused.reason
    refused = node.set_parameters([Parameter('policy', value='active')])[0]
    assert not refused.successful and 'ambiguity_map' in refused.reason
    refused = node.set_parameters([Parameter('flat_threshold', value=0.2)])[0]
    assert not refused.successful and 'flat_threshold' in refused.reason
    assert node.get_parameter('flat_threshold').value == PolicySettings().flat_threshold
    assert node.get_parameter('policy').value == 'fused'  # what is in force: the default
    assert node.set_parameters([Parameter('policy', value='paper')])[0].successful
    fake.mode = 'aliased'
    start(ros, fake)
    ros.wait_for(lambda: fake.decisions, timeout=20)
    assert 'episode 1 (paper): gave up after 1 tap(s)' in fake.decisions[0].reason


def test_a_failing_bridge_and_a_silent_predictor_end_in_stated_give_ups(ros, rig):
    fake = rig(max_tap_retries=1)
    fake.mode = 'fail'
    start(ros, fake)
    ros.wait_for(lambda: fake.decisions, timeout=20)
    failed = fake.decisions[0]
    assert not failed.accepted and 'connection lost' in failed.reason
    assert '2 attempt(s)' in failed.reason and len(fake.goals) == 2
    fake.mode = 'silent'
    start(ros, fake)
    ros.wait_for(lambda: len(fake.decisions) == 2, timeout=20)
    silent = fake.decisions[1]
    assert 'episode 2' in silent.reason and 'no prediction for tap' in silent.reason


def test_a_bridge_that_never_answers_times_out_and_the_next_episode_starts(ros, rig):
    fake = rig(tap_timeout_s=1.0, max_tap_retries=0)
    fake.mode = 'hang'
    start(ros, fake, episodes=2)
    ros.wait_for(lambda: len(fake.decisions) == 2, timeout=20)
    for decision in fake.decisions:
        assert not decision.accepted and 'no tap result within 1 s' in decision.reason
    assert len(fake.hung) == 2  # the second episode did send its goal


def test_a_second_start_while_running_is_refused(ros, rig):
    fake = rig()
    fake.mode = 'silent'
    assert start(ros, fake, episodes=2).accepted
    busy = start(ros, fake)
    assert not busy.accepted and 'running' in busy.message


def test_invalid_start_parameters_stop_the_node(ros):
    from sequential_decision.decision_node import DecisionNode

    for bad in (
        Parameter('policy', value='greedy'),
        Parameter('stimuli', value=[0, 3]),
        Parameter('yaw_limits', value=[-3.0, 3.0]),
        Parameter('ambiguity_map', value='/nonexistent/map.json'),
    ):
        with pytest.raises(ValueError):
            DecisionNode(
                context=ros.context, parameter_overrides=[Parameter('scene', value=SCENE), bad]
            )


def test_every_decision_parameter_is_live_or_read_only(ros):
    """Policy and timeout parameters are in force at once (the settings the next decision
    reads); every other one is read-only."""
    from param_truth import check_parameters
    from sequential_decision.decision_node import DecisionNode

    node = ros.add(
        DecisionNode(context=ros.context, parameter_overrides=[Parameter('scene', value=SCENE)])
    )
    settings = lambda: node.settings  # noqa: E731
    live = {
        'policy': ('paper', lambda: settings().policy),
        'quantities': (['position'], lambda: list(settings().quantities)),
        'max_taps': (3, lambda: settings().max_taps),
        'retap_region_mm': (2.0, lambda: settings().region_mm),
        'retap_region_deg': (10.0, lambda: settings().region_deg),
        'trusted_range_mm': (10.0, lambda: settings().trusted_range_mm),
        'active_region_mm': (8.0, lambda: settings().active_region_mm),
        'flat_outcome': (False, lambda: settings().flat_outcome),
        'flat_threshold': (0.9, lambda: settings().flat_threshold),
        'trust_risk': (0.05, lambda: settings().trust_risk),
        'tap_timeout_s': (12.0, lambda: node.timeouts.tap_timeout_s),
        'prediction_timeout_s': (2.0, lambda: node.timeouts.prediction_timeout_s),
        'retry_delay_s': (0.5, lambda: node.timeouts.retry_delay_s),
        'max_tap_retries': (1, lambda: node.timeouts.max_tap_retries),
    }
    for q in ('position', 'orientation', 'curvature'):
        live[f'threshold.{q}'] = (0.25, lambda q=q: settings().thresholds[q])
        live[f'fused_threshold.{q}'] = (0.75, lambda q=q: settings().fused_thresholds[q])
    check_parameters(node, live)

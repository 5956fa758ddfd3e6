"""decision_node under bad input, in a running graph (private rclpy context, decision_support's
fake bridge and predictor): malformed predictions, predictions for unknown taps, an exception
inside a callback, a predictor without a model, and the flat outcome as a message."""

import copy
import math
import time
from collections import Counter

import pytest
from decision_support import make_rig, start
from isolation import domain


@pytest.fixture(autouse=True)
def _domain(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain(49)))


def _estimate(message, name):
    return next(e for e in message.estimates if e.name == name)


def _set(name, field, values):
    def mutate(m):
        setattr(_estimate(m, name).mixture, field, values)

    return mutate


def _summary(field, value):
    def mutate(m):
        setattr(_estimate(m, 'orientation'), field, value)

    return mutate


def _rename(new):
    def mutate(m):
        _estimate(m, 'orientation').name = new

    return mutate


def _unit(m):
    _estimate(m, 'position').unit = 'mm'


def _duplicate(m):
    m.estimates = [*m.estimates, copy.deepcopy(m.estimates[0])]


def _only_curvature(m):
    m.estimates[0].name, m.estimates[0].unit = 'curvature', 'lroc'
    m.estimates = m.estimates[:1]


def _empty(m):
    m.estimates = []


#: Malformed predictions: (kind, the reason the node must count, how to break a good one).
MALFORMED = [
    ('no estimates', 'no_estimates', _empty),
    ('NaN mean', 'not_finite', _set('position', 'means', [math.nan])),
    ('infinite sigma', 'not_finite', _set('position', 'sigmas', [math.inf])),
    ('NaN entropy', 'not_finite', _summary('entropy', math.nan)),
    ('lengths disagree', 'mismatched_mixture', _set('position', 'weights', [0.5, 0.5])),
    ('no component', 'empty_mixture', lambda m: _components(m, 0)),
    ('10k components', 'oversized_mixture', lambda m: _components(m, 10_000)),
    ('negative weight', 'bad_weight', _set('position', 'weights', [-1.0])),
    ('zero weights', 'bad_weight', _set('position', 'weights', [0.0])),
    ('zero sigma', 'bad_sigma', _set('position', 'sigmas', [0.0])),
    ('negative sigma', 'bad_sigma', _set('orientation', 'sigmas', [-0.02])),
    ('absurd mean 3e38 m', 'out_of_range', _set('position', 'means', [3e38])),
    ('unknown quantity', 'unknown_quantity', _rename('stiffness')),
    ('position in mm', 'wrong_unit', _unit),
    ('position twice', 'duplicate_quantity', _duplicate),
    ('no position or orientation', 'missing_quantity', _only_curvature),
]


def _components(m, n):
    mixture = _estimate(m, 'position').mixture
    mixture.weights, mixture.means, mixture.sigmas = [1.0 / max(n, 1)] * n, [0.0] * n, [0.001] * n


def broken(good, mutate, tap_id):
    message = copy.deepcopy(good)
    message.tap_id = tap_id
    mutate(message)
    return message


def numbers(decision):
    for e in decision.estimates:
        yield from (e.mode, e.mean, e.std, e.entropy)
        yield from (*e.mixture.weights, *e.mixture.means, *e.mixture.sigmas)


def wait_counted(ros, node, expected: Counter, timeout=20.0):
    def counted():
        return all(node.health.rejected[f'prediction.{k}'] >= v for k, v in expected.items())

    try:
        ros.wait_for(counted, timeout=timeout)
    except TimeoutError:
        raise AssertionError(
            f'counted {dict(node.health.rejected)}, sent {dict(expected)}'
        ) from None


def test_fuzzed_predictions_are_refused_by_reason_and_the_node_still_decides(ros):
    from diagnostic_msgs.msg import DiagnosticStatus
    from tactile_common.qos import STATUS_QOS

    fake = make_rig(ros, max_tap_retries=1)
    node = fake.decision
    statuses = []
    fake.node.create_subscription(
        DiagnosticStatus, '/decision/status', statuses.append, STATUS_QOS
    )
    good = fake.prediction(type('Goal', (), {'x': fake.plate.crest_x(3), 'theta': 0.0})(), 1)
    # 1. While idle: >= 200 malformed predictions of 16 kinds and 16 for taps never heard of.
    expected = Counter()
    for round_ in range(13):
        for k, (_kind, reason, mutate) in enumerate(MALFORMED):
            fake.prediction_pub.publish(broken(good, mutate, 1000 + 20 * round_ + k))
            expected[reason] += 1
        unknown = copy.deepcopy(good)
        unknown.tap_id = 900_000 + round_
        fake.prediction_pub.publish(unknown)
        expected['unknown_tap'] += 1
    wait_counted(ros, node, expected)  # one burst: the event QoS keeps every message
    assert sum(expected.values()) >= 200 and len(MALFORMED) >= 10
    assert {k: node.health.rejected[f'prediction.{k}'] for k in expected} == dict(expected)
    assert node.health.rejected['internal_error'] == 0

    # 2. A malformed answer for the awaited tap fails that tap: retried, then decided once.
    #    The prediction comes before its AT_DEPTH, so the node holds it until the id is known.
    def bad_then_good(rig, goal, tap_id):
        answer = rig.prediction(goal, tap_id)
        if len(rig.goals) == 1:
            answer = broken(answer, _set('position', 'sigmas', [0.0]), tap_id)
        rig.prediction_pub.publish(answer)
        time.sleep(0.05)
        rig.at_depth(tap_id)

    fake.respond = bad_then_good
    assert start(ros, fake).accepted
    ros.wait_for(lambda: fake.decisions, timeout=20)
    time.sleep(0.3)  # nothing more comes
    assert len(fake.decisions) == 1 and fake.decisions[0].accepted
    assert len(fake.goals) == 2 and list(fake.decisions[0].tap_ids) == [2]
    assert node.counts['failures'] == 1

    # 3. Every answer malformed: the episode gives up with the reason (2 attempts).
    def always_bad(rig, goal, tap_id):
        rig.at_depth(tap_id)
        rig.prediction_pub.publish(
            broken(rig.prediction(goal, tap_id), _set('position', 'means', [math.nan]), tap_id)
        )

    fake.respond = always_bad
    assert start(ros, fake).accepted
    ros.wait_for(lambda: len(fake.decisions) == 2, timeout=20)
    gave_up = fake.decisions[1]
    assert not gave_up.accepted and gave_up.outcome == gave_up.OUTCOME_GAVE_UP
    assert 'refused (not_finite' in gave_up.reason and '2 attempt(s)' in gave_up.reason

    # 4. Alive: one good tap is answered exactly once, nothing non-finite was ever published.
    fake.respond = None
    assert start(ros, fake).accepted
    ros.wait_for(lambda: len(fake.decisions) == 3, timeout=20)
    time.sleep(0.3)
    assert len(fake.decisions) == 3 and fake.decisions[2].accepted
    assert len(fake.decisions[2].tap_ids) == 1
    assert all(math.isfinite(v) for d in fake.decisions for v in numbers(d))
    assert node.health.rejected['internal_error'] == 0
    # The refusals by reason on ~/status.
    expected['not_finite'] += 2  # the two answers of step 3
    expected['bad_sigma'] += 1  # step 2

    def status_says():
        if not statuses:
            return False
        values = {kv.key: kv.value for kv in statuses[-1].values}
        return all(values.get(f'rejected.prediction.{k}') == str(v) for k, v in expected.items())

    ros.wait_for(status_says, timeout=5)


def test_an_exception_inside_a_callback_ends_the_episode_and_the_node_goes_on(ros, monkeypatch):
    from sequential_decision import decision_core

    fake = make_rig(ros)
    real = decision_core.decide
    calls = []

    def broken_policy(*args, **kwargs):
        calls.append(1)
        if len(calls) == 1:
            raise RuntimeError('policy bug')
        return real(*args, **kwargs)

    monkeypatch.setattr(decision_core, 'decide', broken_policy)
    assert start(ros, fake, episodes=2).accepted
    ros.wait_for(lambda: len(fake.decisions) == 2, timeout=20)
    first, second = fake.decisions
    assert not first.accepted and first.outcome == first.OUTCOME_GAVE_UP
    assert 'episode 1' in first.reason and 'internal error' in first.reason
    assert 'RuntimeError: policy bug' in first.reason
    assert second.accepted and 'episode 2' in second.reason
    assert fake.decision.health.rejected['internal_error'] == 1


def _predictor_status(loaded: bool):
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    return DiagnosticStatus(
        level=DiagnosticStatus.OK if loaded else DiagnosticStatus.WARN,
        name='predictor',
        message='3 models' if loaded else 'no model (models/ is empty): run tactile_ws/demo.sh',
        values=[KeyValue(key='models_loaded', value='true' if loaded else 'false')],
    )


def test_start_is_refused_while_the_predictor_has_no_model(ros):
    from diagnostic_msgs.msg import DiagnosticStatus
    from tactile_common.qos import STATUS_QOS

    fake = make_rig(ros)
    node = fake.decision
    publisher = fake.node.create_publisher(DiagnosticStatus, '/predictor/status', STATUS_QOS)
    assert start(ros, fake).accepted  # no predictor status heard: not refused
    ros.wait_for(lambda: fake.decisions, timeout=20)

    def heard(loaded):
        publisher.publish(_predictor_status(loaded))
        return node.predictor_state and node.predictor_state[0] == str(loaded).lower()

    ros.wait_for(lambda: heard(False), timeout=10)
    refused = start(ros, fake)
    assert not refused.accepted and 'no model' in refused.message
    assert 'tactile_ws/demo.sh' in refused.message and '/predictor/status' in refused.message
    ros.wait_for(lambda: heard(True), timeout=10)
    assert start(ros, fake).accepted
    ros.wait_for(lambda: len(fake.decisions) == 2, timeout=20)
    assert fake.decisions[1].accepted


def test_a_flat_call_is_accepted_with_no_position_and_the_full_posterior(ros, monkeypatch):
    """The core's verdict is forced to 'flat', with a three-component curvature posterior and a
    position estimate the message must not carry."""
    from mdn_perception.mixture import Mixture
    from sequential_decision.fusion import Estimate
    from sequential_decision.policies import Verdict

    from sequential_decision import decision_core

    curvature = Mixture([[0.5, 0.3, 0.2]], [[3.0, 2.9, 3.2]], [[0.1, 0.2, 0.3]])

    def flat(settings, taps, *args, **kwargs):
        estimates = {
            'curvature': Estimate.from_mixture('curvature', curvature),
            'position': Estimate.from_mixture('position', Mixture([[1.0]], [[0.0]], [[5.0]])),
        }
        return Verdict('flat', estimates, 'flat: P(flat surface) 0.99 >= 0.95')

    monkeypatch.setattr(decision_core, 'decide', flat)
    fake = make_rig(ros)
    assert start(ros, fake).accepted
    ros.wait_for(lambda: fake.decisions, timeout=20)
    decision = fake.decisions[0]
    assert decision.accepted and decision.outcome == decision.OUTCOME_FLAT
    assert 'flat: P(flat surface)' in decision.reason
    assert [e.name for e in decision.estimates] == ['curvature']
    mixture = decision.estimates[0].mixture
    assert list(mixture.weights) == pytest.approx([0.5, 0.3, 0.2])
    assert list(mixture.means) == pytest.approx([3.0, 2.9, 3.2])  # LROC: SI is the paper unit
    assert fake.decision.counts['flat'] == 1 and fake.decision.counts['accepted'] == 1


def test_decision_messages_from_episode_outcomes():
    """Position in mm -> m with all components; a non-finite estimate is left out and named."""
    from types import SimpleNamespace

    from mdn_perception.mixture import Mixture
    from sequential_decision.decision_node import decision_message
    from sequential_decision.fusion import Estimate

    from tactile_msgs.msg import Decision

    position = Estimate.from_mixture(
        'position', Mixture([[0.6, 0.4]], [[-2.0, 3.0]], [[0.5, 1.0]])
    )
    base = dict(episode=4, policy='fused', reason='accepted after 2 tap(s)', tap_ids=[7, 8])
    message, dropped = decision_message(
        SimpleNamespace(outcome='localised', estimates={'position': position}, **base)
    )
    assert message.outcome == Decision.OUTCOME_LOCALISED and message.accepted and not dropped
    assert list(message.estimates[0].mixture.means) == pytest.approx([-0.002, 0.003])
    assert list(message.estimates[0].mixture.sigmas) == pytest.approx([0.0005, 0.001])
    assert message.reason == 'episode 4 (fused): accepted after 2 tap(s)'
    broken = Estimate('orientation', math.nan, 0.0, 1.0, 1.0, Mixture([[1.0]], [[0.0]], [[1.0]]))
    message, dropped = decision_message(
        SimpleNamespace(outcome='gave_up', estimates={'orientation': broken}, **base)
    )
    assert message.outcome == Decision.OUTCOME_GAVE_UP and not message.accepted
    assert dropped == ['orientation'] and not message.estimates
    assert 'left out: orientation, not finite' in message.reason


def test_start_names_the_real_predictors_reason_while_it_has_no_model(ros, tmp_path):
    """The status contract with mdn_perception's predictor, end to end: started on an empty
    models folder it says models_loaded false, and ~/start passes its message on."""
    from mdn_perception.predictor_node import PredictorNode
    from rclpy.parameter import Parameter

    ros.add(
        PredictorNode(
            context=ros.context,
            parameter_overrides=[
                Parameter('models', value=str(tmp_path)),
                Parameter('status_period_s', value=0.1),
            ],
        )
    )
    fake = make_rig(ros)
    ros.wait_for(lambda: fake.decision.predictor_state, timeout=10)
    refused = start(ros, fake)
    assert not refused.accepted and 'the predictor cannot answer taps' in refused.message
    assert '(/predictor/status): no model (model directory' in refused.message

"""episodes CLI: each decision's outcome read from the message and reported against the truth,
and the summary's flat counts (ROS-free, from Decision messages)."""

from sequential_decision.episode_metrics import summarise, summary_lines
from sequential_decision.episodes_cli import decision_result, result_lines
from tactile_common.plate import Plate

from tactile_msgs.msg import Decision, GaussianMixture, QuantityEstimate


def decision(outcome, position_m=None):
    estimates = []
    if position_m is not None:
        estimates.append(
            QuantityEstimate(
                name='position',
                unit='m',
                mode=position_m,
                mixture=GaussianMixture(weights=[1.0], means=[position_m], sigmas=[1e-3]),
            )
        )
    return Decision(
        tap_ids=[1, 2],
        estimates=estimates,
        accepted=outcome != Decision.OUTCOME_GAVE_UP,
        outcome=outcome,
        reason='episode 1 (fused): why',
    )


def test_each_outcome_is_reported_and_counted_against_the_truth():
    plate = Plate.load()
    ridge = plate.label(plate.crest_x(3) + 0.002, 0.0)
    flat = plate.label(plate.crest_x(9), 0.0)
    cases = [
        (decision(Decision.OUTCOME_FLAT), flat, 'right: the flat stimulus'),
        (decision(Decision.OUTCOME_FLAT), ridge, 'WRONG: a ridge'),
        (decision(Decision.OUTCOME_LOCALISED, 0.0025), ridge, 'position error +0.50 mm'),
        (decision(Decision.OUTCOME_LOCALISED, 0.0), flat, 'WRONG: the flat stimulus'),
        (decision(Decision.OUTCOME_GAVE_UP), ridge, None),
    ]
    results = []
    for message, truth, line in cases:
        result = decision_result(message, truth)
        results.append(result)
        lines = result_lines(result)
        assert lines[0].startswith(
            {0: '  => LOCALISED', 1: '  => FLAT (nothing to localise)', 2: '  => GAVE UP'}[
                message.outcome
            ]
        )
        if line is None:
            assert len(lines) == 1
        else:
            assert any(line in text for text in lines), lines
    summary = summarise(results)
    assert summary['flat_calls'] == 2 and summary['flat_episodes'] == 2
    assert summary['flat_called_correctly'] == 0.5 and summary['ridges_called_flat'] == 0.3333
    assert summary['given_up'] == 1
    assert any('flat calls 2' in text for text in summary_lines(summary))

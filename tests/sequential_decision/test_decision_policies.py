"""The policies' choices and the episode state machine (ROS-free)."""

import math

import numpy as np
import pytest
from mdn_perception.mixture import Mixture
from sequential_decision.ambiguity import AmbiguityMap, AmbiguityMapError
from sequential_decision.decision_core import EpisodeRunner, SendTap, Timeouts, move_bounds
from sequential_decision.fusion import EpisodeFusion
from sequential_decision.policies import (
    MoveBounds,
    PolicySettings,
    TapRecord,
    decide,
    expected_entropies,
    flat_lroc,
    fuse,
)
from tactile_common.plate import Plate
from tactile_common.tap_targets import Pose2D, TargetLimits

BOUNDS = MoveBounds(-5.0, 5.0, -45.0, 45.0)
FLAT_LROC = Plate.load().lroc(9)


def tap(
    position,
    orientation,
    sigma_p=0.3,
    sigma_o=1.0,
    dx=0.0,
    dtheta=0.0,
    tap_id=1,
    lroc=1.0,
    sigma_c=0.05,
):
    """A tap whose mixtures are Gaussians (one component) or lists of means (equal weights)."""

    def mix(means, sigma, period=None):
        means = np.atleast_1d(means).astype(float)
        k = len(means)
        return Mixture([np.full(k, 1 / k)], [means], [np.full(k, sigma)], period=period)

    return TapRecord(
        tap_id,
        dx,
        dtheta,
        {
            'position': mix(position, sigma_p),
            'orientation': mix(orientation, sigma_o, period=180.0),
            'curvature': mix(lroc, sigma_c),
        },
    )


def settings(policy, **overrides):
    return PolicySettings(policy=policy, **overrides)


def test_paper_policy_accepts_a_sharp_tap_in_the_episode_frame():
    verdict = decide(settings('paper'), [tap(7.0, 20.0, dx=3.0, dtheta=10.0)], BOUNDS, None)
    assert verdict.action == 'accept'
    assert verdict.estimates['position'].mode == pytest.approx(4.0)
    assert verdict.estimates['orientation'].mode == pytest.approx(10.0)
    assert 'accepted after 1 tap' in verdict.reason


def test_paper_policy_retaps_inside_the_region_then_gives_up():
    rng = np.random.default_rng(0)
    aliased = tap([-12.0, 12.0], 0.0, sigma_p=2.0)
    verdict = decide(settings('paper'), [aliased], BOUNDS, rng)
    assert verdict.action == 'retap'
    assert BOUNDS.contains(*verdict.move)
    assert 'position' in verdict.reason and 'orientation' not in verdict.reason.split(';')[0]
    given_up = decide(settings('paper', max_taps=3), [aliased] * 3, BOUNDS, rng)
    assert given_up.action == 'give_up' and 'max_taps' in given_up.reason


def test_paper_policy_judges_each_tap_alone_fused_policy_combines_them():
    # Two moderately uncertain taps that agree: the paper rejects each, fusion accepts both.
    taps = [tap(2.0, 0.0, sigma_p=1.2), tap(4.0, 0.0, sigma_p=1.2, dx=2.0)]
    tuned = {'thresholds': {'position': 1.0, 'orientation': 1.5}}
    tuned['fused_thresholds'] = {'position': 1.5, 'orientation': 2.0}
    paper = decide(settings('paper', **tuned), taps, BOUNDS, np.random.default_rng(0))
    fused = decide(settings('fused', **tuned), taps, BOUNDS, np.random.default_rng(0))
    assert paper.action == 'retap'
    assert fused.action == 'accept'
    assert fused.estimates['position'].mode == pytest.approx(2.0, abs=0.1)
    assert fused.estimates['position'].std < 1.0


def ridge_map():
    """A map of a ridge (LROC 1) where taps within 3 mm of the crest are sharp (0.3 mm, 2 deg)
    and the others aliased: half the mass at the mirrored position, both 2 mm, 20 deg wide."""
    truth = np.repeat(np.linspace(-19.5, 19.5, 40), 4)
    sharp = np.abs(truth) < 3
    position = Mixture(
        np.where(sharp[:, None], [1.0, 0.0], [0.5, 0.5]) + 1e-9,
        np.stack([truth, -truth], axis=1),
        np.where(sharp[:, None], 0.3, 2.0) * np.ones((1, 2)),
    )
    orientation = Mixture(
        np.ones((len(truth), 1)),
        np.zeros((len(truth), 1)),
        np.where(sharp, 2.0, 20.0)[:, None],
        period=180.0,
    )
    return AmbiguityMap.from_predictions(
        truth,
        np.ones_like(truth),
        np.zeros_like(truth),
        {'position': position, 'orientation': orientation},
    )


def test_active_policy_moves_where_the_expected_entropy_is_lowest():
    # The first tap says 'about 8 mm from the crest' (broad): the crest is 8 mm back.
    first = tap(8.0, 0.0, sigma_p=3.0, sigma_o=15.0)
    bounds = MoveBounds(-12.0, 12.0, -45.0, 45.0)
    ridge = ridge_map()
    verdict = decide(settings('active'), [first], bounds, None, ridge)
    assert verdict.action == 'retap'
    assert verdict.move[0] == pytest.approx(-8.0, abs=1.5)
    assert verdict.move[1] == 0.0
    # The chosen move's expected entropy is below that of random moves in the bounds.
    fusion = fuse([first])
    random_moves = np.random.default_rng(0).uniform(bounds.dx_lo, bounds.dx_hi, 50)
    quantities = ('position', 'orientation')
    chosen = expected_entropies(fusion, ridge, quantities, [verdict.move[0]])[0]
    assert chosen < expected_entropies(fusion, ridge, quantities, random_moves).mean() - 1.0
    with pytest.raises(ValueError, match='ambiguity map'):
        decide(settings('active'), [first], bounds, None, None)


def test_expected_entropy_is_the_posterior_entropy_a_sure_tap_would_leave():
    # A sure tap (0.3 mm, 2 deg) on a sharp prior leaves about the product's entropy.
    ridge = ridge_map()
    fusion = EpisodeFusion()
    fusion.add_tap(tap(0.0, 0.0, sigma_p=0.3, sigma_o=2.0).mixtures, 0.0, 0.0)
    [h] = expected_entropies(fusion, ridge, ('position',), [0.0])
    gaussian = 0.5 * np.log(2 * np.pi * np.e * 0.3**2 / 2)  # two 0.3 mm taps fused
    assert h == pytest.approx(gaussian, abs=0.3)


def test_ambiguity_map_file_round_trip_and_corrupt_file(tmp_path):
    original = ridge_map()
    path = tmp_path / 'ambiguity.json'
    original.save(path)
    loaded = AmbiguityMap.load(path)
    assert np.allclose(loaded.log_likelihood('position'), original.log_likelihood('position'))
    path.write_text('{"format": "tactile-ambiguity-map/2", "lroc_levels": [')
    with pytest.raises(AmbiguityMapError, match='unreadable'):
        AmbiguityMap.load(path)
    path.write_text('{"format": "tactile-ambiguity-map/1"}')
    with pytest.raises(AmbiguityMapError, match='older map'):
        AmbiguityMap.load(path)
    with pytest.raises(AmbiguityMapError, match='does not exist'):
        AmbiguityMap.load(tmp_path / 'none.json')


def test_a_flat_surface_is_called_flat_and_a_ridge_is_not():
    assert Plate.load().lroc(8) < flat_lroc() < FLAT_LROC
    on_flat = tap([-10.0, 10.0], 0.0, sigma_p=6.0, sigma_o=30.0, lroc=FLAT_LROC)
    on_ridge = tap([-12.0, 12.0], 0.0, sigma_p=2.0, lroc=1.0)
    rng = np.random.default_rng(0)
    for policy in ('paper', 'fused'):
        verdict = decide(settings(policy), [on_flat], BOUNDS, rng)
        assert verdict.action == 'flat'
        assert set(verdict.estimates) == {'curvature'}  # no position or orientation claimed
        assert verdict.reason.startswith('flat:')
        assert decide(settings(policy), [on_ridge], BOUNDS, rng).action == 'retap'
        off = settings(policy, flat_outcome=False)
        assert decide(off, [on_flat], BOUNDS, rng).action == 'retap'
    # The fused policy adds evidence up: two taps at the boundary say flat, one does not.
    doubtful = tap([-10.0, 10.0], 0.0, sigma_p=6.0, lroc=flat_lroc() + 0.1, sigma_c=0.1)
    strict = settings('fused', flat_threshold=0.9)  # one tap: P(flat) 0.84, two: 0.92
    assert decide(strict, [doubtful], BOUNDS, rng).action == 'retap'
    assert decide(strict, [doubtful, doubtful], BOUNDS, rng).action == 'flat'
    with pytest.raises(ValueError, match='flat_threshold'):
        PolicySettings(flat_threshold=0.2).validate()


def test_a_flat_episode_ends_accepted_with_the_flat_outcome():
    r = runner('fused')
    r.begin()
    r.on_tap_id(1)
    r.on_prediction(1, tap([-10.0, 10.0], 0.0, sigma_p=6.0, lroc=FLAT_LROC).mixtures)
    assert r.done and r.outcome.accepted and r.outcome.outcome == 'flat'
    assert set(r.outcome.estimates) == {'curvature'}
    sharp = runner('fused')
    sharp.begin()
    sharp.on_tap_id(1)
    sharp.on_prediction(1, tap(4.0, 20.0).mixtures)
    assert sharp.outcome.outcome == 'localised' and sharp.outcome.accepted
    given_up = runner('paper', max_taps=1, flat_outcome=False)
    given_up.begin()
    given_up.on_tap_id(1)
    given_up.on_prediction(1, tap([-10.0, 10.0], 0.0, sigma_p=6.0, lroc=FLAT_LROC).mixtures)
    assert given_up.outcome.outcome == 'gave_up' and not given_up.outcome.accepted


def test_final_verdicts_carry_the_full_fused_posterior():
    taps = [tap([-4.0, 4.0], 0.0, sigma_p=1.5)]
    accepting = settings('fused', fused_thresholds={'position': 9.0, 'orientation': 9.0})
    verdict = decide(accepting, taps, BOUNDS, None)
    assert verdict.action == 'accept'
    position = verdict.estimates['position']
    assert 2 <= position.mixture.n_components <= 16
    assert set(np.round(position.mixture.mode_numerical(), 0)) <= {-4.0, 4.0}
    retap = decide(settings('fused'), taps, BOUNDS, np.random.default_rng(0))
    assert retap.action == 'retap' and retap.estimates['position'].mixture.n_components == 1


def test_settings_are_validated():
    with pytest.raises(ValueError, match='policy'):
        PolicySettings(policy='greedy').validate()
    with pytest.raises(ValueError, match='quantity'):
        PolicySettings(quantities=('colour',)).validate()
    with pytest.raises(ValueError, match='max_taps'):
        PolicySettings(max_taps=0).validate()


# -- the episode state machine ----------------------------------------------------------------

LIMITS = TargetLimits(
    workspace=(-0.33, 0.33, -0.1, 0.1),
    yaw_limits=(-math.pi / 2, math.pi / 2),
    blocks=((-0.03, 0.03), (0.04, 0.10)),
)


class Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def runner(policy='paper', clock=None, **overrides):
    current = settings(policy, **overrides)
    return EpisodeRunner(
        1,
        Pose2D(0.004, 0.0, math.radians(20)),
        lambda: current,
        LIMITS,
        Timeouts(tap_timeout_s=5.0, prediction_timeout_s=1.0, retry_delay_s=0.5),
        np.random.default_rng(1),
        clock=clock or Clock(),
    )


def test_an_episode_accepts_on_the_first_sharp_tap():
    r = runner()
    [first] = r.begin()
    assert isinstance(first, SendTap) and first.pose == r.start
    r.on_tap_id(11)
    assert r.on_prediction(11, tap(4.0, 20.0).mixtures) == []
    assert r.done and r.outcome.accepted
    assert r.outcome.tap_ids == [11]
    assert r.outcome.estimates['position'].mode == pytest.approx(4.0)


def test_a_retap_waits_for_the_bridge_and_stays_in_the_block_and_limits():
    r = runner()
    r.begin()
    r.on_tap_id(1)
    assert r.on_prediction(1, tap([-12.0, 12.0], 20.0, sigma_p=2.0).mixtures) == []
    [second] = r.on_tap_result(True, 1, '')  # sent only once the first tap is done
    assert isinstance(second, SendTap)
    assert LIMITS.refusal(second.pose, r.block) is None
    assert abs(second.move[0]) <= 5.0 and abs(second.move[1]) <= 45.0


def test_a_prediction_before_the_tap_id_is_claimed_later():
    r = runner()
    r.begin()
    r.on_prediction(3, tap(4.0, 20.0).mixtures)
    assert not r.done
    r.on_tap_result(True, 3, '')
    assert r.done and r.outcome.accepted and r.outcome.tap_ids == [3]


def test_a_failed_tap_is_retried_then_given_up_with_the_reason():
    clock = Clock()
    r = runner(clock=clock)
    r.begin()
    lost = 'connection lost during the move to tap approach pose'
    assert r.on_tap_result(False, 0, lost) == []
    clock.now += 0.6
    [retry] = r.poll()
    assert retry.pose == r.start and retry.attempt == 1
    r.on_tap_result(False, 0, 'refused: current pose unknown (not connected); not moving')
    clock.now += 0.6
    assert r.poll() == []  # the second retry waits twice as long
    clock.now += 0.5
    [again] = r.poll()
    assert again.attempt == 2
    r.on_tap_result(False, 0, lost)
    # The robot was not there: one more delay shows whether a fault is under way (status
    # lags); with nothing missing, the spent attempts give the episode up.
    assert not r.done
    clock.now += 2.1
    assert r.poll() == [] and r.done and not r.outcome.accepted
    assert 'connection lost' in r.outcome.reason and '3 attempt(s)' in r.outcome.reason


def test_a_refused_tap_is_not_retried():
    r = runner()
    r.begin()
    r.on_tap_result(False, 0, 'refused: tap depth 8.00 mm outside [0, 5.00] mm')
    assert r.done and 'refused' in r.outcome.reason


def test_a_silent_predictor_and_a_stalled_bridge_time_out():
    clock = Clock()
    r = runner(clock=clock)
    r.begin()
    r.on_tap_result(True, 5, '')
    clock.now += 1.1
    assert r.poll() == []  # waiting to retry
    assert 'no prediction for tap 5' in r.failures[-1]
    clock.now += 0.6
    [retry] = r.poll()
    clock.now += 5.1
    r.poll()
    assert 'no tap result within 5 s' in r.failures[-1]


def test_targets_outside_the_block_are_never_asked_for():
    start = Pose2D(0.025, 0.0, 0.0)  # 5 mm inside the block's edge at 30 mm
    bounds = move_bounds(LIMITS, start, 10.0, 45.0)
    assert bounds.dx_hi <= 5.0 and bounds.dx_lo == pytest.approx(-10.0)
    refusal = LIMITS.refusal(start.moved(6.0, 0.0))
    assert 'outside the stimulus block' in refusal
    assert 'yaw' in LIMITS.refusal(start.moved(0.0, 100.0))
    with pytest.raises(ValueError, match='no stimulus block'):
        move_bounds(LIMITS, Pose2D(0.035, 0.0, 0.0), 5.0, 45.0)


def test_settings_changed_mid_episode_apply_to_the_next_decision():
    current = {'s': settings('paper', max_taps=5)}
    r = EpisodeRunner(
        1,
        Pose2D(0.0, 0.0, 0.0),
        lambda: current['s'],
        LIMITS,
        Timeouts(),
        np.random.default_rng(0),
        clock=Clock(),
    )
    r.begin()
    r.on_tap_id(1)
    r.on_prediction(1, tap([-12.0, 12.0], 0.0, sigma_p=2.0).mixtures)
    r.on_tap_result(True, 1, '')
    current['s'] = settings('paper', max_taps=2)  # ros2 param set max_taps 2
    r.on_tap_id(2)
    r.on_prediction(2, tap([-12.0, 12.0], 0.0, sigma_p=2.0).mixtures)
    assert r.done and 'gave up after 2 tap(s)' in r.outcome.reason


def test_summary_figures_are_wrap_aware_and_count_give_ups():
    from sequential_decision.episode_metrics import EpisodeResult, summarise

    truth = {'position': 1.0, 'orientation': 89.0, 'curvature': 1.0}
    results = [
        EpisodeResult(True, 1, truth, {'position': 1.3, 'orientation': -89.0}),
        EpisodeResult(True, 3, truth, {'position': 0.6, 'orientation': 87.0}),
        EpisodeResult(False, 8, truth, {}),
    ]
    summary = summarise(results)
    assert summary['orientation_rms_deg'] == pytest.approx(2.0)  # 89 vs -89 is 2 deg
    assert summary['position_rms_mm'] == pytest.approx(np.sqrt((0.09 + 0.16) / 2), abs=1e-3)
    assert summary['taps_per_decision'] == 2.0 and summary['taps_per_episode'] == 4.0
    assert summary['give_up_rate'] == pytest.approx(1 / 3, abs=1e-3)
    assert summary['tap_rejection_rate'] == pytest.approx(10 / 12, abs=1e-3)
    assert summary['curvature_rms_lroc'] is None


def test_summary_counts_flat_calls_wrong_and_correct_answers():
    from sequential_decision.episode_metrics import EpisodeResult, summarise

    ridge = {'position': 0.0, 'orientation': 0.0, 'curvature': 1.0, 'flat': False}
    flat = {'position': 3.0, 'orientation': 0.0, 'curvature': FLAT_LROC, 'flat': True}
    results = [
        EpisodeResult(True, 1, ridge, {'position': 0.5, 'orientation': 4.0}, outcome='localised'),
        EpisodeResult(True, 1, ridge, {'position': 1.5, 'orientation': 1.0}, outcome='localised'),
        EpisodeResult(True, 2, ridge, {'position': 0.2, 'orientation': 12.0}, outcome='localised'),
        EpisodeResult(True, 1, ridge, {'curvature': 2.2}, outcome='flat'),
        EpisodeResult(True, 1, flat, {'curvature': 2.2}, outcome='flat'),
        EpisodeResult(True, 1, flat, {'curvature': 2.2}, outcome='flat'),
        EpisodeResult(True, 1, flat, {'position': 3.0, 'orientation': 0.0}, outcome='localised'),
        EpisodeResult(False, 6, flat, {}, outcome='gave_up'),
    ]
    summary = summarise(results)
    assert summary['accepted'] == 7 and summary['given_up'] == 1
    assert summary['flat_calls'] == 3 and summary['flat_episodes'] == 4
    assert summary['flat_called_correctly'] == 0.5  # 2 of the 4 flat episodes
    assert summary['ridges_called_flat'] == 0.25  # 1 of the 4 ridge episodes
    assert summary['flat_localised'] == 1
    # Wrong: 12 deg off, and the localised flat stimulus; of 4 localised decisions.
    assert summary['wrong_accepted_count'] == 2 and summary['wrong_accepted'] == 0.5
    # Correct: the first ridge localisation and the two right flat calls, of 8 episodes.
    assert summary['correct_rate'] == pytest.approx(3 / 8)
    # RMS over the ridges' localisations only.
    expected = np.sqrt((0.25 + 2.25 + 0.04) / 3)
    assert summary['position_rms_mm'] == pytest.approx(expected, abs=1e-3)


def test_fused_retaps_stay_where_the_next_tap_is_inside_the_trusted_range():
    # 'About 11 mm from the crest': moving further out would leave the models' range.
    first = tap(11.0, 0.0, sigma_p=1.6)
    bounds = MoveBounds(-5.0, 5.0, -45.0, 45.0)
    rng = np.random.default_rng(0)
    strict = {'position': 0.0, 'orientation': 0.0, 'curvature': 0.0}  # one tap never suffices
    fused = settings('fused', trusted_range_mm=12.0, fused_thresholds=strict)
    moves = [decide(fused, [first], bounds, rng).move[0] for _ in range(50)]
    assert max(moves) <= 1.3  # 11 + dx stays within ~12 mm
    assert min(moves) < -3.0  # while the rest of the region is still drawn from
    paper_rule = settings('paper', thresholds=strict)
    paper = [decide(paper_rule, [first], bounds, rng).move[0] for _ in range(50)]
    assert max(paper) > 3.0  # the paper's rule ignores the estimate


def test_ambiguity_map_cli_from_model_files(tmp_path, tiny_models):
    from mdn_perception.model_file import save_model
    from sequential_decision.ambiguity_cli import main
    from tactile_common.dataset import DatasetWriter

    save_model(tiny_models['mdn'], tmp_path / 'position.pt')
    (tmp_path / 'broken.pt').write_bytes(b'not a model')
    x = np.repeat(tiny_models['x'], 1, axis=0)[:200]
    n = len(x)
    data = tmp_path / 'taps.h5'
    with DatasetWriter(str(data), n_markers=x.shape[1] // 2) as writer:
        rng = np.random.default_rng(0)
        writer.append(
            x,
            rng.uniform(-15, 15, n),
            rng.uniform(-90, 90, n),
            np.full(n, 1.0),
            np.ones(n),
            np.ones(n, bool),
        )
        writer.finish()
    out = tmp_path / 'ambiguity.json'
    assert main(['--models', str(tmp_path), '--data', str(data), '--out', str(out)]) == 0
    assert AmbiguityMap.load(out).quantities == ('position',)
    empty = tmp_path / 'empty'
    empty.mkdir()
    assert main(['--models', str(empty), '--data', str(data), '--out', str(out)]) == 1

"""collect's ROS-free core: the plan (generate_dataset's poses, seeded, resumable), the pose
checks before anything is sent, retries and skips of lost taps and dropped controllers, the
data set and its report. A fake tapper stands in for the bridge and tracker."""

import json
import math

import numpy as np
import pytest
from tactile_common.dataset import DatasetError, load_dataset, partial_path
from tactile_common.plate import Plate
from tactile_common.tap_targets import Pose2D
from tactile_tools.collect_core import (
    CollectedTap,
    CollectError,
    Collector,
    PoseCheck,
    RetryPolicy,
    TapFailed,
    plan_taps,
    report_path,
    tap_with_retries,
)
from tactip_driver.mcap_to_dataset import Observation

from tactile_tools import collect

PLATE = Plate()
TARGET = Pose2D(0.0, 0.0, 0.0)
WORKSPACE = (-0.33, 0.33, -0.10, 0.10)
YAW = (-math.pi / 2, math.pi / 2)
ATTRS = {'source': 'recording', 'seed': 3, 'params_json': '{"test": 1}'}


def small_plan(seed=3, taps=4, stimuli=(2, 7), position=15.0):
    return plan_taps(list(stimuli), taps, seed, position, 90.0, 3)


def default_check():
    return PoseCheck.from_ranges(PLATE, WORKSPACE, YAW)


def displacement_at(target) -> np.ndarray:
    """A displacement that depends on the pose, so rows can be told apart and checked."""
    return np.linspace(0.0, 3.0, 254, dtype=np.float32) * target.x * 100 + target.theta


class FakeTapper:
    """Answers taps like the graph would; ``failures`` maps a call number to a TapFailed."""

    def __init__(self, failures=None, markers=127, interrupt_at=None):
        self.failures = dict(failures or {})
        self.markers, self.interrupt_at = markers, interrupt_at
        self.targets, self.calls = [], 0

    def tap(self, target):
        self.calls += 1
        if self.calls == self.interrupt_at:
            raise KeyboardInterrupt
        failure = self.failures.get(self.calls)
        if failure is not None:
            raise failure
        self.targets.append(target)
        # The tracker filled a lost marker in every third tap.
        filled = int(self.calls % 3 == 0)
        observation = Observation(1000 + self.calls, 0, displacement_at(target), None, filled)
        return CollectedTap(observation, self.markers, self.markers - 1, 5)


POLICY = RetryPolicy(2, 1.0, 3)


def collector(tmp_path, tapper, plan=None, policy=POLICY, attrs=ATTRS, **kw):
    sleeps = []
    made = Collector(
        tmp_path / 'set.h5',
        plan or small_plan(),
        default_check(),
        tapper,
        attrs,
        policy,
        sleep=sleeps.append,
        **kw,
    )
    return made, sleeps


def test_the_plan_is_generate_datasets_poses_and_seeded(tmp_path):
    from sim_tactip import generate_dataset

    out = tmp_path / 'sim.h5'
    args = ['--stimuli', '2,7', '--taps-per-stimulus', '7', '--seed', '3', '--batch', '3']
    assert generate_dataset.main(args + ['--out', str(out), '--quiet']) == 0
    generated = load_dataset(out)
    plan = plan_taps([2, 7], 7, 3, 15.0, 90.0, 3)
    assert [t.index for t in plan] == list(range(14))
    np.testing.assert_array_equal([t.stimulus for t in plan], generated.stimulus)
    np.testing.assert_allclose([t.position_mm for t in plan], generated.position_mm, rtol=1e-6)
    np.testing.assert_allclose(
        [t.orientation_deg for t in plan], generated.orientation_deg, rtol=1e-6
    )
    assert plan == plan_taps([2, 7], 7, 3, 15.0, 90.0, 3)
    other = plan_taps([2, 7], 7, 4, 15.0, 90.0, 3)
    assert [t.position_mm for t in other] != [t.position_mm for t in plan]
    wide = plan_taps([5], 200, 0, 15.0, 90.0, 50)
    assert max(abs(t.position_mm) for t in wide) <= 15.0
    assert max(abs(t.orientation_deg) for t in wide) <= 90.0


def test_every_row_carries_the_commanded_labels(tmp_path):
    tapper = FakeTapper()
    made, _ = collector(tmp_path, tapper)
    report = made.run()
    assert report.complete and report.written == 8 and not report.skips
    data = load_dataset(tmp_path / 'set.h5')
    plan = small_plan()
    np.testing.assert_allclose(data.position_mm, [t.position_mm for t in plan], rtol=1e-6)
    np.testing.assert_allclose(data.orientation_deg, [t.orientation_deg for t in plan], rtol=1e-6)
    np.testing.assert_array_equal(data.stimulus, [t.stimulus for t in plan])
    np.testing.assert_allclose(data.lroc, [PLATE.lroc(t.stimulus) for t in plan], rtol=1e-6)
    # The poses sent are the labels' poses on the plate.
    for target, tap in zip(tapper.targets, plan, strict=True):
        label = PLATE.label(target.x, target.theta)
        assert label.stimulus == tap.stimulus
        assert label.position_mm == pytest.approx(tap.position_mm, abs=1e-9)
        assert math.degrees(target.theta) == pytest.approx(tap.orientation_deg)
    np.testing.assert_array_equal(data.displacement[3], displacement_at(tapper.targets[3]))
    assert list(data.extra['plan_index']) == list(range(8))
    assert list(data.extra['tap_id']) == list(range(1001, 1009))
    assert set(data.extra['n_tracked']) == {126} and set(data.extra['attempts']) == {1}
    assert list(data.n_filled) == [0, 0, 1, 0, 0, 1, 0, 0]
    saved = json.loads(open(report_path(tmp_path / 'set.h5')).read())
    assert saved['complete'] and saved['written'] == 8 and saved['skipped'] == 0
    assert saved['filled_taps'] == 2 and saved['filled_markers'] == 2
    assert '2 lost markers filled by the tracker in 2 taps' in report.summary()


def test_poses_outside_the_limits_are_refused_before_any_tap(tmp_path):
    tapper = FakeTapper()
    narrow = PoseCheck.from_ranges(PLATE, (-0.33, 0.33, 0.01, 0.10), YAW)  # y = 0 is outside
    with pytest.raises(CollectError, match='8 of 8 planned taps lie outside'):
        Collector(tmp_path / 'a.h5', small_plan(), narrow, tapper, ATTRS)
    yaw = PoseCheck.from_ranges(PLATE, WORKSPACE, (-math.pi / 4, math.pi / 4))
    with pytest.raises(CollectError, match='yaw'):
        Collector(tmp_path / 'a.h5', small_plan(), yaw, tapper, ATTRS)
    beyond = small_plan(position=35.0)  # wider than a stimulus block (+/-30 mm)
    with pytest.raises(CollectError, match='beyond stimulus'):
        Collector(tmp_path / 'a.h5', beyond, default_check(), tapper, ATTRS)
    box = PoseCheck.from_ranges(PLATE, (-0.10, 0.33, -0.10, 0.10), YAW)  # stimulus 2: x -210 mm
    with pytest.raises(CollectError, match='outside the workspace'):
        Collector(tmp_path / 'a.h5', small_plan(), box, tapper, ATTRS)
    assert tapper.calls == 0
    assert not (tmp_path / 'a.h5').exists() and not (tmp_path / 'a.h5.partial').exists()


def test_retries_back_off_then_a_tap_succeeds_or_is_skipped():
    lost = TapFailed('lost', 'lost tap: no TapObservation')
    sleeps = []
    tapper = FakeTapper({1: lost, 2: lost})
    attempts = tap_with_retries(tapper.tap, TARGET, RetryPolicy(3, 0.5), sleeps.append)
    assert attempts.tap is not None and attempts.count == 3 and sleeps == [0.5, 1.0]

    sleeps.clear()
    dropped = TapFailed.from_result('connection lost during the move to tap depth pose')
    assert dropped.may_retry
    tapper = FakeTapper({n: dropped for n in range(1, 10)})
    attempts = tap_with_retries(tapper.tap, TARGET, RetryPolicy(3, 0.5), sleeps.append)
    # The robot was not there: one more delay lets a fault show in the status before the skip.
    assert attempts.tap is None and attempts.count == 4 and sleeps == [0.5, 1.0, 2.0, 4.0]

    # A refusal on the bridge's limits would be refused again: no retry.
    refused = TapFailed.from_result('refused: tap depth pose: z = 4.0 mm is outside the workspace')
    assert not refused.may_retry
    sleeps.clear()
    attempts = tap_with_retries(
        FakeTapper({1: refused}).tap, TARGET, RetryPolicy(3), sleeps.append
    )
    assert attempts.tap is None and attempts.count == 1 and sleeps == []
    # The bridge reconnecting refuses with 'current pose unknown': that one passes.
    assert TapFailed.from_result('refused: current pose unknown (reconnecting)').may_retry


def test_a_skipped_tap_is_reported_with_its_reason_and_the_rest_collected(tmp_path):
    lost = TapFailed('lost', 'lost tap: no TapObservation for tap_id 7 within 5 s')
    tapper = FakeTapper({3: lost, 4: lost, 5: lost})  # the third tap: first try and 2 retries
    made, sleeps = collector(tmp_path, tapper)
    report = made.run()
    assert report.complete and report.written == 7 and report.retries == 2
    assert sleeps == [1.0, 2.0]
    (skip,) = report.skips
    assert skip['index'] == 2 and skip['kind'] == 'lost' and skip['attempts'] == 3
    assert 'no TapObservation' in skip['reason']
    data = load_dataset(tmp_path / 'set.h5')
    assert 2 not in list(data.extra['plan_index']) and len(data) == 7
    saved = json.loads(open(report_path(tmp_path / 'set.h5')).read())
    assert saved['skipped_by_kind'] == {'lost': 1}
    assert saved['this_run']['failures_by_kind'] == {'lost': 3}
    assert 'skipped tap 2' in report.summary()


def test_a_rig_that_stays_down_stops_the_run_which_resumes_where_it_stopped(tmp_path):
    down = TapFailed('unavailable', 'no Tap action server (bridge down?)')
    # Taps 0 and 1 succeed, then every attempt fails: 3 skips in a row stop the run.
    tapper = FakeTapper({n: down for n in range(3, 100)})
    made, _ = collector(tmp_path, tapper)
    report = made.run()
    assert not report.complete and '3 taps in a row skipped' in report.stopped
    assert report.written == 2 and len(report.skips) == 3
    assert not (tmp_path / 'set.h5').exists() and (tmp_path / 'set.h5.partial').exists()

    again, _ = collector(tmp_path, FakeTapper())
    assert again.next_index == 5
    report = again.run()
    assert report.complete and report.done_before == 5 and report.written == 5
    assert [s['index'] for s in report.skips] == [2, 3, 4]  # the first run's skips, kept
    data = load_dataset(tmp_path / 'set.h5')
    assert list(data.extra['plan_index']) == [0, 1, 5, 6, 7]


def test_an_interrupted_run_resumes_to_the_file_an_uninterrupted_one_writes(tmp_path):
    whole_dir = tmp_path / 'whole'
    whole_dir.mkdir()
    collector(whole_dir, FakeTapper())[0].run()
    made, _ = collector(tmp_path, FakeTapper(interrupt_at=5))
    with pytest.raises(KeyboardInterrupt):
        made.run()
    partial = load_dataset(partial_path(tmp_path / 'set.h5'), allow_incomplete=True)
    assert len(partial) == 4 and not (tmp_path / 'set.h5').exists()
    assert 'interrupted' in json.loads(open(report_path(tmp_path / 'set.h5')).read())['stopped']
    # Other parameters cannot resume it; the same ones finish it.
    with pytest.raises(DatasetError, match='params_json'):
        collector(tmp_path, FakeTapper(), attrs={**ATTRS, 'params_json': '{"test": 2}'})
    resumed, _ = collector(tmp_path, FakeTapper())
    assert resumed.run().complete
    a, b = load_dataset(whole_dir / 'set.h5'), load_dataset(tmp_path / 'set.h5')
    np.testing.assert_array_equal(a.displacement, b.displacement)
    np.testing.assert_array_equal(a.position_mm, b.position_mm)
    np.testing.assert_array_equal(a.extra['plan_index'], b.extra['plan_index'])
    # --restart starts again from the first tap.
    (tmp_path / 'set.h5').rename(tmp_path / 'done.h5')
    made, _ = collector(tmp_path, FakeTapper(interrupt_at=3))
    with pytest.raises(KeyboardInterrupt):
        made.run()
    restarted, _ = collector(tmp_path, FakeTapper(), restart=True)
    assert restarted.next_index == 0 and restarted.run().written == 8


def test_observations_unfit_for_the_set_are_skipped_not_mixed_in(tmp_path):
    class Odd(FakeTapper):
        def tap(self, target):
            got = super().tap(target)
            if self.calls == 3:
                got.n_markers = 331
            if self.calls in (5, 6, 7):  # NaN: retried twice, then skipped
                got.observation.displacement[10] = np.nan
            return got

    made, _ = collector(tmp_path, Odd())
    report = made.run()
    assert [s['kind'] for s in report.skips] == ['markers', 'not finite'] and report.written == 6
    assert 'new reference' in report.skips[0]['reason']
    assert np.isfinite(load_dataset(tmp_path / 'set.h5').displacement).all()


def test_the_cli_refuses_bad_arguments_before_touching_the_rig(tmp_path, capsys):
    out = str(tmp_path / 'x.h5')
    assert collect.main(['--out', out, '--position-range-mm', '35', '--stimuli', '5']) == 2
    assert 'beyond stimulus 5' in capsys.readouterr().err
    assert collect.main(['--out', out, '--workspace-mm', '0', '330', '-100', '100']) == 2
    assert 'outside the workspace' in capsys.readouterr().err
    assert collect.main(['--out', out, '--observation-timeout', '0']) == 2
    (tmp_path / 'x.h5').write_text('')
    assert collect.main(['--out', out]) == 2
    assert 'already exists' in capsys.readouterr().err


def test_the_fast_path_reference_measures_against_the_simulators_own_noise(tmp_path):
    from sim_tactip.fast_path import FastPathReference

    from sim_tactip import generate_dataset

    out = tmp_path / 'sim.h5'
    args = ['--stimuli', '3,6', '--taps-per-stimulus', '20', '--seed', '9', '--quiet']
    assert generate_dataset.main(args + ['--out', str(out)]) == 0
    data = load_dataset(out)
    labels = (data.stimulus, data.position_mm, data.orientation_deg, 4.0)
    with FastPathReference() as reference:
        truth, noisy = reference.taps(*labels)
        generated = reference.agreement(data.displacement, *labels)
        exact = reference.agreement(truth, *labels)
    assert truth.shape == noisy.shape == data.displacement.shape
    # generate_dataset's taps are the noisy fast path: as far from the truth as its noise.
    assert 0.8 <= generated['ratio'] <= 1.25, generated
    assert exact['observed_rms_px'] == 0.0 and generated['taps'] == 40


class Rig:
    """A fault in time: the rig is missing while ``down`` calls of ``missing`` remain."""

    def __init__(self):
        self.down = 0
        self.checks = 0

    def missing(self):
        self.checks += 1
        if self.down:
            self.down -= 1
            return 'robot: the bridge is not connected to the controller (for 3 s)'
        return ''


def test_a_fault_mid_run_pauses_the_run_and_its_tap_is_retried_not_skipped(tmp_path):
    """The controller goes away during taps 3 and 4 (3 failed attempts each, more than the
    retries): the run pauses, retries them uncounted, and writes what an undisturbed run does."""
    whole_dir = tmp_path / 'whole'
    whole_dir.mkdir()
    collector(whole_dir, FakeTapper())[0].run()
    rig = Rig()
    dropped = TapFailed.from_result('connection lost during the move to tap depth pose')

    class Faulty(FakeTapper):
        def tap(self, target):
            if self.calls + 1 in (3, 4, 5, 6, 7, 8):
                rig.down = 5  # the status says so after the failure: 5 checks, 1 s of pauses
            return super().tap(target)

    made, sleeps = collector(
        tmp_path, Faulty({n: dropped for n in (3, 4, 5, 6, 7, 8)}), missing=rig.missing
    )
    report = made.run()
    assert report.complete and not report.skips and report.written == 8
    assert report.pauses == 6 and sleeps.count(0.2) == 30  # paused in 0.2 s steps
    a, b = load_dataset(whole_dir / 'set.h5'), load_dataset(tmp_path / 'set.h5')
    for column in ('position_mm', 'orientation_deg', 'lroc', 'stimulus'):
        np.testing.assert_array_equal(getattr(a, column), getattr(b, column))
    np.testing.assert_array_equal(a.displacement, b.displacement)
    assert 'paused 6 time(s)' in report.summary()


def test_a_fault_longer_than_the_wait_stops_the_run_resumable_without_a_skip(tmp_path):
    from tactile_tools.collect_core import RetryPolicy as Policy

    rig = Rig()
    clock = [0.0]

    def sleep(seconds):
        clock[0] += seconds

    class Dies(FakeTapper):
        def tap(self, target):
            if self.calls == 2:
                rig.down = 10**6  # gone for good after the third tap's first attempt
            return super().tap(target)

    dropped = TapFailed.from_result('refused: current pose unknown (not connected); not moving')
    made = Collector(
        tmp_path / 'set.h5',
        small_plan(),
        default_check(),
        Dies({3: dropped}),
        ATTRS,
        Policy(2, 1.0, 3, fault_wait_s=30.0),
        sleep=sleep,
        clock=lambda: clock[0],
        missing=rig.missing,
    )
    report = made.run()
    assert not report.complete and not report.skips and report.written == 2
    assert 'waited 30 s (--fault-wait) for: robot: the bridge is not connected' in report.stopped
    again, _ = collector(tmp_path, FakeTapper())
    assert again.next_index == 2 and again.run().complete

"""collect's ROS-free core: the sampling plan, the pose checks, one tap with its retries, and
the data set with its report.

The plan is the paper's sampling (tactile_common.tap_sampling, the same draws as
``generate_dataset`` given the same arguments). Every planned pose is checked against the plate
(``Plate.tap_target``: the stimulus's block) and the workspace (the decision core's
``TargetLimits``) before the first tap is sent. Each tap goes through a ``Tapper`` (the ROS
side: Tap action plus TapObservation); a failure it may survive (a lost tap, a dropped or
unavailable controller, a busy bridge) is retried after a delay that doubles, then the tap is
skipped with the reason. A run of skips in a row means the rig is down: collecting stops,
resumable.

A fault is waited out instead (tactile_common.readiness): before each attempt, and after a
failed one, collecting pauses while a dependency is missing (the bridge not connected to the
controller, the tracker without camera frames or silent, no Tap action server) and goes on
when it is back; the attempt the fault failed is not counted, so a tap interrupted by the fault
is retried, not skipped. A pause longer than ``fault_wait_s`` stops the run, resumable.

Rows are written one tap at a time to the data set's ``.partial``, together with the plan
index to go on from and the skipped taps (file attributes ``collect_next`` and
``collect_skipped``), so an interrupted run resumed with the same command taps only what is
left, and only the finished file is renamed into place (tactile_common.dataset).
"""

from __future__ import annotations

import json
import os
import time
from collections import Counter
from dataclasses import asdict, dataclass, field

import numpy as np
from tactile_common.atomic_file import write_atomically
from tactile_common.dataset import FILLED_COLUMN, DatasetWriter, load_dataset, partial_path
from tactile_common.plate import N_STIMULI, Plate, PlateError
from tactile_common.readiness import robot_unavailable
from tactile_common.tap_sampling import sample_batches
from tactile_common.tap_targets import Pose2D, TargetLimits, retryable
from tactip_driver.mcap_to_dataset import Observation, label_row

#: Per-row columns a collected set carries beside the labels (``n_filled``: the tracker's count
#: of lost markers it filled by the one rule, tactile_common.lost_markers).
EXTRA_COLUMNS = {
    FILLED_COLUMN: 'int',
    'tap_id': 'int',
    'plan_index': 'int',
    'attempts': 'int',
    'n_tracked': 'int',
    'frames_averaged': 'int',
}
NEXT_ATTR = 'collect_next'
SKIPPED_ATTR = 'collect_skipped'


class CollectError(Exception):
    """The collection cannot start or go on; the text says why."""


class FaultTimeout(Exception):
    """A dependency stayed missing longer than the fault wait: the run stops, resumable."""


@dataclass(frozen=True)
class PlannedTap:
    """One tap of the plan, in the paper's units."""

    index: int
    stimulus: int
    position_mm: float
    orientation_deg: float


def plan_taps(
    stimuli,
    taps_per_stimulus: int,
    seed: int,
    position_range_mm: float,
    orientation_range_deg: float,
    batch: int,
) -> list[PlannedTap]:
    """Every tap of the plan in order (the poses ``generate_dataset`` draws for these values)."""
    return [
        PlannedTap(taps.first + i, taps.stimulus, float(p), float(o))
        for taps in sample_batches(
            stimuli, taps_per_stimulus, seed, position_range_mm, orientation_range_deg, batch
        )
        for i, (p, o) in enumerate(zip(taps.position_mm, taps.orientation_deg, strict=True))
    ]


class PoseCheck:
    """Where a planned tap goes in the work frame, and whether it may go there."""

    def __init__(self, plate: Plate, limits: TargetLimits, y_m: float = 0.0):
        self.plate, self.limits, self.y_m = plate, limits, y_m

    @classmethod
    def from_ranges(cls, plate: Plate, workspace_m, yaw_limits_rad, y_m: float = 0.0) -> PoseCheck:
        """The check with a workspace box (x_lo, x_hi, y_lo, y_hi, m) and yaw limits (rad)."""
        blocks = tuple(plate.block(k) for k in range(1, N_STIMULI + 1))
        return cls(plate, TargetLimits(tuple(workspace_m), tuple(yaw_limits_rad), blocks), y_m)

    def refusal(self, tap: PlannedTap) -> str | None:
        """Why ``tap`` may not be sent (None when it may)."""
        try:
            x, theta = self.plate.tap_target(tap.stimulus, tap.position_mm, tap.orientation_deg)
        except PlateError as error:
            return str(error)
        return self.limits.refusal(Pose2D(x, self.y_m, theta), self.plate.block(tap.stimulus))

    def target(self, tap: PlannedTap) -> Pose2D:
        """The work-frame pose of a tap that passed ``refusal``."""
        x, theta = self.plate.tap_target(tap.stimulus, tap.position_mm, tap.orientation_deg)
        return Pose2D(x, self.y_m, theta)

    def check_plan(self, plan) -> None:
        """CollectError naming the refused taps, if any; nothing is sent before this passes."""
        refused = [(tap, reason) for tap in plan if (reason := self.refusal(tap)) is not None]
        if refused:
            tap, reason = refused[0]
            raise CollectError(
                f'{len(refused)} of {len(plan)} planned taps lie outside the limits, e.g. tap '
                f'{tap.index} (stimulus {tap.stimulus}, {tap.position_mm:.1f} mm, '
                f'{tap.orientation_deg:.1f} deg): {reason}; narrow the ranges or widen the '
                'workspace'
            )


@dataclass
class CollectedTap:
    """What the graph saw of one tap."""

    observation: Observation  # tap_id, stamp, displacement (px), pose
    n_markers: int
    n_tracked: int
    frames_averaged: int


class TapFailed(Exception):
    """A tap that gave no observation: ``kind`` for the report's counts, the text for people.

    Kinds: 'unavailable' (no Tap action server or no answer), 'rejected' (goal not accepted),
    'no result' (none within the timeout), 'failed' (the bridge's failure message),
    'lost' (no TapObservation within the timeout), 'not finite' (NaN or inf in the
    displacement: the tracker fills lost markers, another producer may not), 'markers' (the
    observation's marker count is not the data set's).
    """

    def __init__(self, kind: str, reason: str, may_retry: bool = True):
        super().__init__(reason)
        self.kind, self.reason, self.may_retry = kind, reason, may_retry

    @classmethod
    def from_result(cls, message: str) -> TapFailed:
        """A failed Tap result: retried unless the bridge refused it on its limits."""
        return cls('failed', f'tap failed: {message}', retryable(message))


@dataclass(frozen=True)
class RetryPolicy:
    retries: int = 3  # attempts after the first
    backoff_s: float = 1.0  # before the first retry; doubles with each
    max_consecutive_skips: int = 5  # this many skipped taps in a row stop the collection
    fault_wait_s: float = 600.0  # the longest pause for a missing dependency

    def __post_init__(self):
        if self.retries < 0 or not self.backoff_s >= 0 or self.max_consecutive_skips < 1:
            raise ValueError('need retries >= 0, backoff_s >= 0, max_consecutive_skips >= 1')
        if not self.fault_wait_s > 0:
            raise ValueError('need fault_wait_s > 0')


@dataclass
class Attempts:
    """The outcome of one planned tap: what it gave (None when skipped) and what failed."""

    tap: CollectedTap | None
    failures: list  # TapFailed, in order
    paused_s: float = 0.0  # time waiting for missing dependencies
    waits: int = 0  # pauses for them

    @property
    def count(self) -> int:
        return len(self.failures) + (self.tap is not None)


def tap_with_retries(
    tap, target: Pose2D, policy: RetryPolicy, sleep=time.sleep, wait_ready=lambda: 0.0
) -> Attempts:
    """Call ``tap(target)`` until it gives a CollectedTap, raises a TapFailed it cannot
    survive, or the retries are spent.

    ``wait_ready()`` pauses while a dependency is missing and returns the seconds it waited
    (FaultTimeout past the bound). It runs before every attempt and after the delay that follows
    a failure: a failure followed by a pause was the fault's and is not counted. A failure that
    says the robot was not there gets that delay even with the retries spent, so a fault the
    status shows a moment later is still waited out.
    """
    failures, delay, counted = [], policy.backoff_s, 0
    attempts = Attempts(None, failures)

    def pause() -> float:
        waited = wait_ready()
        attempts.paused_s += waited
        attempts.waits += waited > 0
        return waited

    pause()
    while True:
        try:
            attempts.tap = tap(target)
            return attempts
        except TapFailed as failure:
            failures.append(failure)
            if not failure.may_retry:
                return attempts
            hint = failure.kind == 'unavailable' or robot_unavailable(failure.reason)
        if counted >= policy.retries and not hint:
            return attempts
        sleep(delay)
        if pause():
            continue  # the fault's attempt: not counted
        if counted >= policy.retries:
            return attempts
        counted += 1
        delay *= 2


@dataclass
class Report:
    """One run's account, written beside the data set as JSON and summed up on stdout."""

    out: str
    planned: int
    done_before: int = 0  # plan index this run started from (a resumed run)
    written: int = 0  # rows in the file
    skips: list = field(default_factory=list)  # every skipped tap of the file, all runs
    attempted: int = 0  # planned taps this run went through
    retries: int = 0  # this run
    failures: Counter = field(default_factory=Counter)  # by kind, this run
    elapsed_s: float = 0.0
    complete: bool = False
    stopped: str = ''  # why the run stopped before the end of the plan
    filled_taps: int = 0  # rows of the file with lost markers filled by the tracker
    filled_markers: int = 0  # their filled markers, all rows (values: twice this)
    pauses: int = 0  # this run: waits for a missing dependency
    paused_s: float = 0.0  # this run: their time

    def as_dict(self) -> dict:
        per_tap = self.elapsed_s / self.attempted if self.attempted else None
        return {
            'out': self.out,
            'complete': self.complete,
            'stopped': self.stopped,
            'planned': self.planned,
            'written': self.written,
            'skipped': len(self.skips),
            'skipped_by_kind': dict(Counter(skip['kind'] for skip in self.skips)),
            'skips': self.skips,
            'filled_taps': self.filled_taps,
            'filled_markers': self.filled_markers,
            'this_run': {
                'started_at_tap': self.done_before,
                'taps': self.attempted,
                'retries': self.retries,
                'failures_by_kind': dict(self.failures),
                'elapsed_s': round(self.elapsed_s, 1),
                's_per_tap': round(per_tap, 2) if per_tap is not None else None,
                'pauses': self.pauses,
                'paused_s': round(self.paused_s, 1),
            },
        }

    def summary(self) -> str:
        """A few lines for stdout."""
        data = self.as_dict()
        run = data['this_run']
        state = 'complete' if self.complete else f'NOT complete ({self.stopped})'
        lines = [
            f'collect: {self.out}: {state}; {self.written} of {self.planned} taps written, '
            f'{len(self.skips)} skipped; {self.filled_markers} lost markers filled by the '
            f'tracker in {self.filled_taps} taps',
            f'  this run: {run["taps"]} taps from tap {self.done_before} in '
            f'{run["elapsed_s"]:.0f} s ({run["s_per_tap"] or 0:.2f} s per tap), '
            f'{self.retries} retries',
        ]
        if self.pauses:
            lines.append(
                f'  paused {self.pauses} time(s), {self.paused_s:.0f} s in all, waiting for the '
                'rig (the taps a fault failed were retried)'
            )
        if self.failures:
            lines.append(
                '  failures: ' + ', '.join(f'{k} {n}' for k, n in sorted(self.failures.items()))
            )
        for skip in self.skips[:10]:
            lines.append(
                f'  skipped tap {skip["index"]} (stimulus {skip["stimulus"]}, '
                f'{skip["position_mm"]:.1f} mm, {skip["orientation_deg"]:.1f} deg) after '
                f'{skip["attempts"]} attempts: {skip["reason"]}'
            )
        if len(self.skips) > 10:
            lines.append(f'  ... {len(self.skips) - 10} more in {report_path(self.out)}')
        return '\n'.join(lines)


def report_path(out) -> str:
    """The report's file beside the data set."""
    return os.fspath(out) + '.report.json'


class Collector:
    """Goes through the plan: checks, taps with retries, writes each row as it comes."""

    def __init__(
        self,
        out,
        plan: list,
        check: PoseCheck,
        tapper,
        attrs: dict,
        policy: RetryPolicy = RetryPolicy(),
        contact_threshold_px: float = 1.0,
        restart: bool = False,
        sleep=time.sleep,
        clock=time.monotonic,
        missing=lambda: '',
    ):
        """``missing()``: '' or what is missing now (Readiness.summary); ``sleep(s)``: let that
        many seconds pass (the ROS side hears the statuses meanwhile)."""
        check.check_plan(plan)
        self.missing = missing
        self.progress = None
        self.out, self.plan, self.check, self.tapper = os.fspath(out), plan, check, tapper
        self.attrs, self.policy = attrs, policy
        self.contact_threshold_px = contact_threshold_px
        self.sleep, self.clock = sleep, clock
        if restart and os.path.exists(partial_path(self.out)):
            os.unlink(partial_path(self.out))
        self.writer = None
        self.next_index, self.skips = 0, []
        self.filled = []  # n_filled of every row in the file
        if os.path.exists(partial_path(self.out)):
            existing = load_dataset(partial_path(self.out), allow_incomplete=True)
            self.filled = [int(n) for n in existing.extra.get(FILLED_COLUMN, [])]
            self._open(existing.n_markers)
            state = self.writer.attrs
            self.next_index = int(state.get(NEXT_ATTR, 0))
            self.skips = json.loads(state.get(SKIPPED_ATTR, '[]'))

    def _open(self, n_markers: int) -> None:
        self.writer = DatasetWriter(
            self.out, n_markers, self.attrs, resume=True, extra_columns=EXTRA_COLUMNS
        )

    def _progress_attrs(self, index: int) -> dict:
        return {NEXT_ATTR: index + 1, SKIPPED_ATTR: json.dumps(self.skips)}

    def _write(self, tap: PlannedTap, got: CollectedTap, attempts: int) -> None:
        if self.writer is None:
            self._open(got.n_markers)
        row = label_row(
            got.observation,
            {
                'stimulus': tap.stimulus,
                'position_mm': tap.position_mm,
                'orientation_deg': tap.orientation_deg,
                'lroc': self.check.plate.lroc(tap.stimulus),
            },
            None,
            self.contact_threshold_px,
        )
        self.writer.append(
            got.observation.displacement[None, :],
            row['position_mm'],
            row['orientation_deg'],
            row['lroc'],
            row['stimulus'],
            row['contact'],
            extra={
                FILLED_COLUMN: got.observation.n_filled,
                'tap_id': got.observation.tap_id,
                'plan_index': tap.index,
                'attempts': attempts,
                'n_tracked': got.n_tracked,
                'frames_averaged': got.frames_averaged,
            },
            attrs=self._progress_attrs(tap.index),
        )
        self.filled.append(got.observation.n_filled)

    def _skip(self, tap: PlannedTap, attempts: Attempts) -> None:
        last = attempts.failures[-1]
        self.skips.append(
            {**asdict(tap), 'kind': last.kind, 'reason': last.reason, 'attempts': attempts.count}
        )
        if self.writer is not None:
            width = 2 * self.writer.n_markers
            self.writer.append(
                np.empty((0, width), np.float32),
                *([[]] * 5),
                extra={name: [] for name in EXTRA_COLUMNS},
                attrs=self._progress_attrs(tap.index),
            )

    def _tap(self, target: Pose2D) -> CollectedTap:
        """One tap through the tapper; its observation must have the data set's markers."""
        got = self.tapper.tap(target)
        if not np.isfinite(got.observation.displacement).all():
            raise TapFailed('not finite', 'the observation\'s displacement holds NaN or inf')
        if self.writer is not None and got.n_markers != self.writer.n_markers:
            raise TapFailed(
                'markers',
                f'the observation has {got.n_markers} markers, the data set '
                f'{self.writer.n_markers} (did the tracker take a new reference?)',
                may_retry=False,
            )
        return got

    def _wait_ready(self) -> float:
        """Pause while a dependency is missing; the seconds paused. FaultTimeout past the
        policy's fault wait."""
        missing = self.missing()
        if not missing:
            return 0.0
        started = self.clock()
        while missing:
            waited = self.clock() - started
            if waited > self.policy.fault_wait_s:
                raise FaultTimeout(
                    f'waited {waited:.0f} s (--fault-wait) for: {missing}; fix the rig and run '
                    'the same command again to go on'
                )
            if self.progress is not None:
                self.progress.set_postfix_str(f'paused, waiting for: {missing}'[:120])
            self.sleep(0.2)
            missing = self.missing()
        if self.progress is not None:
            self.progress.set_postfix_str('')
        return self.clock() - started

    def run(self, progress=None) -> Report:
        """Collect what is left of the plan; ``progress`` (a tqdm bar) is advanced per tap.

        KeyboardInterrupt propagates after the report is updated: the ``.partial`` keeps the
        rows written so far.
        """
        report = Report(self.out, len(self.plan), done_before=self.next_index, skips=self.skips)
        started = self.clock()
        in_a_row = 0
        self.progress = progress
        try:
            for tap in self.plan[self.next_index :]:
                attempts = tap_with_retries(
                    self._tap, self.check.target(tap), self.policy, self.sleep, self._wait_ready
                )
                report.attempted += 1
                report.pauses += attempts.waits
                report.paused_s += attempts.paused_s
                report.retries += max(0, attempts.count - 1)
                report.failures.update(failure.kind for failure in attempts.failures)
                if attempts.tap is not None:
                    self._write(tap, attempts.tap, attempts.count)
                    in_a_row = 0
                else:
                    self._skip(tap, attempts)
                    in_a_row += 1
                self.next_index = tap.index + 1
                if progress is not None:
                    progress.set_postfix(skipped=len(self.skips), retries=report.retries)
                    progress.update(1)
                if in_a_row >= self.policy.max_consecutive_skips:
                    report.stopped = (
                        f'{in_a_row} taps in a row skipped, the last: {self.skips[-1]["reason"]}; '
                        'fix the rig and run the same command again to go on'
                    )
                    break
            else:
                if self.writer is None:
                    report.stopped = 'no tap gave an observation'
                else:
                    report.complete = True
        except FaultTimeout as error:
            report.stopped = str(error)
        except KeyboardInterrupt:
            report.stopped = 'interrupted; run the same command again to go on'
            raise
        finally:
            report.elapsed_s = self.clock() - started
            if self.writer is not None:
                report.written = self.writer.n_written
                report.filled_taps = sum(n > 0 for n in self.filled)
                report.filled_markers = sum(n for n in self.filled if n > 0)
            if report.complete:
                self.writer.finish()
            elif self.writer is not None:
                self.writer.close()
            write_atomically(report_path(self.out), json.dumps(report.as_dict(), indent=1))
        return report


__all__ = [
    'Attempts',
    'CollectError',
    'CollectedTap',
    'Collector',
    'FaultTimeout',
    'PlannedTap',
    'PoseCheck',
    'Report',
    'RetryPolicy',
    'TapFailed',
    'plan_taps',
    'report_path',
    'tap_with_retries',
]

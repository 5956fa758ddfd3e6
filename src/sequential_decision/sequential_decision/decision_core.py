"""One episode of the sequential decision as a ROS-free state machine.

An episode starts with the sensor above a stimulus at a pose the perception
does not know. The runner asks for a tap at the start pose, takes each tap's
prediction, asks the policy (``policies.decide``) whether to accept, re-tap
(at a move from the start, which the robot makes exactly) or give up, and
ends with one ``EpisodeOutcome``: 'localised' (accepted with estimates),
'flat' (accepted: nothing to localise, only the curvature estimate) or
'gave_up' (with the reason). The node feeds it events (tap result, the
tap's id from AT_DEPTH, the prediction) and calls ``poll`` on a timer; every
wait has a deadline, and each failure ends in a retry or a give-up with the
reason:

- a tap that fails, is rejected, or has no result within ``tap_timeout_s``:
  retried after ``retry_delay_s`` (doubling with each retry) up to
  ``max_tap_retries`` times (a dropped controller connection fails the tap
  and the bridge refuses taps until it has reconnected); a tap the bridge
  refused on its limits is not retried;
- a tap that succeeded but whose prediction does not come within
  ``prediction_timeout_s`` of its result (no observation, predictor silent):
  retried the same way;
- a fault (``unavailable()`` names a missing dependency: the controller, the camera, the
  predictor; or the tap failed because the robot was not there): the retry waits until the
  dependency is back and the attempt the fault failed is not counted; the node bounds the wait
  (``abandon`` gives the episode up with the reason).

Targets are checked against ``TargetLimits`` (workspace box, yaw limits, the
stimulus block the episode started over) before they are asked for, so a
target outside them is never sent.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from tactile_common.readiness import robot_unavailable
from tactile_common.tap_targets import Pose2D, TargetLimits, retryable

from .policies import MoveBounds, PolicySettings, TapRecord, decide


def move_bounds(
    limits: TargetLimits, start: Pose2D, region_mm: float, region_deg: float
) -> MoveBounds:
    """Moves from ``start`` inside the re-tap region, the block, the box and the yaw limits."""
    block = limits.block_of(start.x)
    if block is None:
        raise ValueError(f'the start x {start.x * 1e3:.1f} mm is over no stimulus block')
    x_lo = max(block[0], limits.workspace[0])
    x_hi = min(block[1], limits.workspace[1])
    dx_lo = max(-region_mm, (x_lo - start.x) * 1e3)
    dx_hi = min(region_mm, (x_hi - start.x) * 1e3)
    dth_lo = max(-region_deg, math.degrees(limits.yaw_limits[0] - start.theta))
    dth_hi = min(region_deg, math.degrees(limits.yaw_limits[1] - start.theta))
    # Rounding must never let a bound step outside the limits.
    return MoveBounds(
        math.nextafter(dx_lo, 0.0) if dx_lo < 0 else dx_lo,
        math.nextafter(dx_hi, 0.0) if dx_hi > 0 else dx_hi,
        math.nextafter(dth_lo, 0.0) if dth_lo < 0 else dth_lo,
        math.nextafter(dth_hi, 0.0) if dth_hi > 0 else dth_hi,
    )


@dataclass
class Timeouts:
    tap_timeout_s: float = 30.0
    prediction_timeout_s: float = 3.0
    retry_delay_s: float = 1.0
    max_tap_retries: int = 2

    def validate(self) -> None:
        if min(self.tap_timeout_s, self.prediction_timeout_s) <= 0 or self.retry_delay_s < 0:
            raise ValueError('timeouts must be positive and the retry delay non-negative')
        if self.max_tap_retries < 0:
            raise ValueError('max_tap_retries must be >= 0')


@dataclass(frozen=True)
class SendTap:
    """Ask the robot for a tap at ``pose`` (checked against the limits)."""

    episode: int
    pose: Pose2D
    move: tuple  # (dx_mm, dtheta_deg) from the start
    attempt: int


#: How an episode may end; the first two are accepted.
OUTCOMES = ('localised', 'flat', 'gave_up')
#: The outcome of each final verdict.
VERDICT_OUTCOMES = {'accept': 'localised', 'flat': 'flat', 'give_up': 'gave_up'}


@dataclass
class EpisodeOutcome:
    """How an episode ended: ``outcome`` is one of OUTCOMES; ``accepted`` unless it gave up.

    For 'flat', ``estimates`` holds no position or orientation claim (only the curvature
    that supports the call) and ``reason`` starts with 'flat:'.
    """

    episode: int
    accepted: bool
    reason: str
    estimates: dict  # quantity -> fusion.Estimate in the episode frame (may be empty)
    tap_ids: list
    start: Pose2D
    policy: str
    failures: list = field(default_factory=list)
    outcome: str = 'gave_up'


class EpisodeRunner:
    """The states of one episode: tapping -> (prediction) -> decide -> tapping | done."""

    def __init__(
        self,
        episode: int,
        start: Pose2D,
        settings_source,
        limits: TargetLimits,
        timeouts: Timeouts,
        rng: np.random.Generator,
        ambiguity=None,
        clock=time.monotonic,
        unavailable=lambda: '',
    ):
        self.episode = episode
        self.start = start
        self._settings_source = settings_source  # callable -> PolicySettings (live parameters)
        self.limits = limits
        self.block = limits.block_of(start.x)
        self.timeouts = timeouts
        self.rng = rng
        self.ambiguity = ambiguity
        self.clock = clock
        #: callable -> '' or what is missing now (tactile_common.readiness.Readiness.summary)
        self.unavailable = unavailable
        #: The retry waited for a fault (its failed attempt is not counted).
        self.held = False
        self.taps: list[TapRecord] = []
        self.failures: list[str] = []
        #: When the latest verdict had all it needed (its prediction and the tap's result):
        #: the node measures from here to the goal or decision it sends.
        self.ready_at: float | None = None
        self.outcome: EpisodeOutcome | None = None
        self.state = 'idle'
        self.move = (0.0, 0.0)
        self.attempt = 0
        self.deadline = math.inf
        self.tap_id: int | None = None
        self.tap_done = False
        self.prediction = None  # (tap_id, mixtures, received_at)
        self.pending: tuple | None = None  # a verdict's next move, sent once the tap is done
        self._unclaimed: dict = {}  # predictions that came before their tap's id
        self.last_verdict = None

    # -- helpers ---------------------------------------------------------------------------

    @property
    def settings(self) -> PolicySettings:
        return self._settings_source()

    def _send(self, move: tuple) -> list:
        pose = self.start.moved(*move)
        refusal = self.limits.refusal(pose, self.block)
        if refusal:
            return self._finish('gave_up', f'target refused before sending: {refusal}')
        self.move = move
        self.state = 'tapping'
        self.tap_id = None
        self.tap_done = False
        self.prediction = None
        self._unclaimed = {}
        self.deadline = self.clock() + self.timeouts.tap_timeout_s
        return [SendTap(self.episode, pose, move, self.attempt)]

    def _finish(self, outcome: str, reason: str, estimates=None) -> list:
        self.state = 'done'
        self.deadline = math.inf
        if estimates is None:
            estimates = self.last_verdict.estimates if self.last_verdict else {}
        self.outcome = EpisodeOutcome(
            episode=self.episode,
            accepted=outcome != 'gave_up',
            outcome=outcome,
            reason=reason,
            estimates=estimates,
            tap_ids=[t.tap_id for t in self.taps],
            start=self.start,
            policy=self.settings.policy,
            failures=list(self.failures),
        )
        return []

    def _failed(self, why: str, retry: bool = True) -> list:
        """A tap attempt failed: retry it after the delay, or give up with the reason.

        In a fault (something missing now, or the robot was not there) the retry is planned even
        with the attempts spent: ``poll`` decides once the delay has passed, by whether it had
        to wait for the fault."""
        self.failures.append(why)
        if self.pending is not None:
            # The tap was observed and decided on before it failed (e.g. while retracting):
            # what is retried is the next tap.
            self.move, self.pending = self.pending, None
            self.attempt = 0
        fault = robot_unavailable(why) or bool(self.unavailable())
        if retry and (fault or self.attempt < self.timeouts.max_tap_retries):
            self.attempt += 1
            self.held = False
            self.state = 'waiting_retry'
            # Doubling delays: a bridge reconnecting with backoff gets the time it needs.
            delay = self.timeouts.retry_delay_s * 2 ** (self.attempt - 1)
            self.deadline = self.clock() + delay
            return []
        tries = self.attempt + 1
        return self._finish('gave_up', f'gave up: {why} ({tries} attempt(s) at this target)')

    # -- events ------------------------------------------------------------------------------

    def begin(self) -> list:
        refusal = self.limits.refusal(self.start, self.block)
        if refusal:
            return self._finish('gave_up', f'start pose refused: {refusal}')
        return self._send((0.0, 0.0))

    def on_tap_id(self, tap_id: int) -> list:
        """The bridge's AT_DEPTH for the tap in flight: its id."""
        if self.state == 'tapping' and self.tap_id is None:
            return self._claim(int(tap_id))
        return []

    def on_tap_result(self, success: bool, tap_id: int, message: str) -> list:
        """The Tap action's result (or the node's own failure: goal rejected, no server)."""
        if self.state not in ('tapping', 'awaiting_prediction') or self.tap_done:
            return []
        self.tap_done = True
        if not success:
            return self._failed(
                f'tap failed: {message or "no reason given"}', retry=retryable(message)
            )
        actions = self._claim(int(tap_id)) if self.tap_id is None else []
        if self.done:
            return actions
        if self.pending is not None:
            return self._after_verdict(self.clock())
        if self.prediction is not None:
            return actions
        self.state = 'awaiting_prediction'
        self.deadline = self.clock() + self.timeouts.prediction_timeout_s
        return actions

    def on_prediction(self, tap_id: int, mixtures: dict) -> list:
        """A prediction; used only when it is for the tap in flight."""
        if self.state not in ('tapping', 'awaiting_prediction') or self.prediction is not None:
            return []
        if self.tap_id is None:
            # Before the tap's id is known (delivery order across topics is not fixed).
            self._unclaimed = {**self._unclaimed, int(tap_id): mixtures}
            return []
        if self.tap_id != int(tap_id):
            return []
        self.prediction = (int(tap_id), mixtures, self.clock())
        return self._decide()

    def on_prediction_refused(self, tap_id: int, why: str) -> list:
        """The prediction for the tap in flight could not be used (the node's checks): a
        failed attempt, retried or given up with ``why`` like a prediction that never came."""
        if self.state not in ('tapping', 'awaiting_prediction') or self.prediction is not None:
            return []
        if self.tap_id is None or self.tap_id != int(tap_id):
            return []
        return self._failed(why)

    def _claim(self, tap_id: int) -> list:
        self.tap_id = tap_id
        unclaimed, self._unclaimed = self._unclaimed, {}
        if tap_id in unclaimed:
            return self.on_prediction(tap_id, unclaimed[tap_id])
        return []

    def abandon(self, reason: str) -> list:
        """Give the episode up with ``reason`` (the node's bound on waiting out a fault)."""
        if self.done:
            return []
        return self._finish('gave_up', f'gave up: {reason}')

    def poll(self) -> list:
        """Deadlines: call periodically (the node's timer)."""
        if self.state == 'waiting_retry' and self.unavailable():
            # A fault seen while the retry waits, however short: its attempt is not counted,
            # and the retry waits for it to pass (the node bounds the wait).
            self.held = True
            return []
        if self.clock() < self.deadline:
            return []
        if self.state == 'tapping':
            return self._failed(
                f'no tap result within {self.timeouts.tap_timeout_s:g} s '
                '(controller connection dropped or bridge stalled?)'
            )
        if self.state == 'awaiting_prediction':
            return self._failed(
                f'no prediction for tap {self.tap_id} within '
                f'{self.timeouts.prediction_timeout_s:g} s of its result '
                '(no observation, or the predictor is silent)'
            )
        if self.state == 'waiting_retry':
            if self.held:
                self.attempt -= 1  # the attempt the fault failed was not the target's
            elif self.attempt > self.timeouts.max_tap_retries:
                return self._finish(
                    'gave_up',
                    f'gave up: {self.failures[-1]} ({self.attempt} attempt(s) at this target)',
                )
            self.held = False
            return self._send(self.move)
        return []

    # -- deciding ----------------------------------------------------------------------------

    def _decide(self) -> list:
        tap_id, mixtures, _received = self.prediction
        self.taps.append(TapRecord(tap_id, self.move[0], self.move[1], mixtures))
        settings = self.settings
        bounds = move_bounds(self.limits, self.start, *settings.region())
        try:
            verdict = decide(settings, self.taps, bounds, self.rng, self.ambiguity)
        except ValueError as error:
            return self._finish('gave_up', f'cannot decide: {error}')
        self.last_verdict = verdict
        if verdict.action == 'retap':
            self.pending = verdict.move
            if not self.tap_done:
                return []  # the bridge is still retracting; send when the result comes
        return self._after_verdict(self.prediction[2])

    def _after_verdict(self, ready_since: float) -> list:
        verdict = self.last_verdict
        self.ready_at = max(ready_since, self.prediction[2])
        if verdict.action in VERDICT_OUTCOMES:
            return self._finish(
                VERDICT_OUTCOMES[verdict.action], verdict.reason, verdict.estimates
            )
        move, self.pending = self.pending, None
        self.attempt = 0
        return self._send(move)

    @property
    def done(self) -> bool:
        return self.state == 'done'

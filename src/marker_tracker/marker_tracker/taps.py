"""One observation per robot tap: the mean displacement of the N frames taken at depth.

The paper's protocol: when the robot reports AT_DEPTH for a tap, the next
``n_frames`` frames (5) are averaged into one 2n-vector. Frames captured before
the AT_DEPTH stamp (still in flight when the event arrived) do not count, nor do
frames where fewer than ``min_tracked`` markers (and at least one) were matched. The
robot dwells at depth for a while and then retracts without an event in between, so frames
captured more than ``window_s`` after the AT_DEPTH stamp (the dwell; 0 = no
limit) end the tap too. If the frames do not arrive within ``timeout_s`` of the
event, or the tap ends (DONE, FAILED, a new AT_DEPTH, a frame past the window)
first, nothing is emitted and the failure is reported instead: a short average,
or one that includes the retract, is never passed off as a full one.

Lost markers: each marker's value is the mean over the frames where it was tracked. A
marker tracked in none of them is ``filled``: the mean of its per-frame values, which the
tracker filled by the one lost-marker rule (``tactile_common.lost_markers``, the mean of
the neighbours' displacement; the rule is linear, so this is the rule applied to the tap).

Stamps (capture times) and ``now`` (a monotonic clock) are float seconds; ROS-free.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from tactile_common.tap_phase import AT_DEPTH, DONE, FAILED


@dataclass
class TapObservationData:
    """An averaged tap observation."""

    tap_id: int
    displacement: np.ndarray  # (2n,) float32, px
    n_tracked: int  # markers tracked in every averaged frame
    frames_averaged: int
    stamp: float  # capture time of the last averaged frame, s
    #: (n,) True where the marker was tracked in none of the frames: its value is filled.
    filled: np.ndarray | None = None

    @property
    def n_filled(self) -> int:
        return 0 if self.filled is None else int(self.filled.sum())


@dataclass
class TapFailure:
    """A tap that produced no observation, and why."""

    tap_id: int
    reason: str  # 'timeout', 'ended', 'superseded' or 'window'
    frames_collected: int
    message: str


class TapAggregator:
    """Collects the frames after AT_DEPTH; at most one tap pending at a time."""

    def __init__(
        self,
        n_frames: int = 5,
        timeout_s: float = 2.0,
        min_tracked: int = 1,
        window_s: float = 0.0,
    ):
        if n_frames < 1:
            raise ValueError(f'tap n_frames must be >= 1, got {n_frames}')
        if timeout_s <= 0:
            raise ValueError(f'tap timeout_s must be > 0, got {timeout_s}')
        if window_s < 0:
            raise ValueError(f'tap window_s must be >= 0 (0 = no limit), got {window_s}')
        self.n_frames = n_frames
        self.timeout_s = timeout_s
        self.window_s = window_s
        self.min_tracked = min_tracked
        self._pending = None

    @property
    def pending_tap(self) -> int | None:
        return None if self._pending is None else self._pending['tap_id']

    def on_event(self, tap_id: int, phase: int, stamp: float, now: float) -> TapFailure | None:
        """Handle a TapEvent; returns the failure of a pending tap that this event ends, if any."""
        pending = self._pending
        if phase == AT_DEPTH:
            failure = None
            if pending is not None:
                failure = self._fail(
                    'superseded',
                    f'tap {tap_id} reached depth before tap '
                    f'{pending["tap_id"]} collected its frames',
                )
            self._pending = {
                'tap_id': tap_id,
                'stamp': stamp,
                'deadline': now + self.timeout_s,
                'sum': None,
                'tracked_sum': None,
                'tracked_frames': None,
                'frames': 0,
                'last_stamp': stamp,
            }
            return failure
        if phase in (DONE, FAILED) and pending is not None and pending['tap_id'] == tap_id:
            return self._fail(
                'ended',
                f'tap {tap_id} {"finished" if phase == DONE else "failed"} after '
                f'{pending["frames"]} of {self.n_frames} frames at depth',
            )
        return None

    def on_frame(
        self, displacement: np.ndarray, tracked: np.ndarray, stamp: float, now: float
    ) -> TapObservationData | TapFailure | None:
        """Offer one tracked frame; returns an observation when the tap's frames are complete."""
        pending = self._pending
        if pending is None:
            return None
        if now > pending['deadline']:
            return self.check_timeout(now)
        if self.window_s and stamp > pending['stamp'] + self.window_s:
            return self._fail(
                'window',
                f'tap {pending["tap_id"]}: only {pending["frames"]} of {self.n_frames} '
                f'frames captured within {self.window_s:g} s of AT_DEPTH',
            )
        if stamp < pending['stamp'] or int(np.sum(tracked)) < max(self.min_tracked, 1):
            return None
        displacement = np.asarray(displacement, dtype=np.float64).reshape(-1, 2)
        tracked = np.asarray(tracked, bool)
        if pending['sum'] is None:
            pending['sum'] = np.zeros_like(displacement)
            pending['tracked_sum'] = np.zeros_like(displacement)
            pending['tracked_frames'] = np.zeros(len(tracked), np.int64)
        pending['sum'] += displacement
        pending['tracked_sum'][tracked] += displacement[tracked]
        pending['tracked_frames'] += tracked
        pending['frames'] += 1
        pending['last_stamp'] = stamp
        if pending['frames'] < self.n_frames:
            return None
        self._pending = None
        count = pending['tracked_frames']
        filled = count == 0
        mean = pending['sum'] / pending['frames']
        mean[~filled] = pending['tracked_sum'][~filled] / count[~filled, None]
        return TapObservationData(
            tap_id=pending['tap_id'],
            displacement=mean.reshape(-1).astype(np.float32),
            n_tracked=int((count == pending['frames']).sum()),
            frames_averaged=pending['frames'],
            stamp=pending['last_stamp'],
            filled=filled,
        )

    def check_timeout(self, now: float) -> TapFailure | None:
        """Fail the pending tap if its deadline passed (call periodically)."""
        pending = self._pending
        if pending is None or now <= pending['deadline']:
            return None
        return self._fail(
            'timeout',
            f'tap {pending["tap_id"]}: only {pending["frames"]} of '
            f'{self.n_frames} frames within {self.timeout_s:g} s of AT_DEPTH',
        )

    def cancel(self) -> TapFailure | None:
        """Drop the pending tap (e.g. the reference was reset under it)."""
        if self._pending is None:
            return None
        return self._fail('ended', f'tap {self._pending["tap_id"]} cancelled: tracker reset')

    def _fail(self, reason: str, message: str) -> TapFailure:
        pending, self._pending = self._pending, None
        return TapFailure(pending['tap_id'], reason, pending['frames'], message)

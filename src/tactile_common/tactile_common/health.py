"""Counting what a node accepted and rejected, and deciding when to warn.

ROS-free: nodes feed it and publish ``snapshot()`` on their ``~/status``
topic (see ``tactile_common.node_support.status_message``). Warnings are
rate-limited per reason so a flood of bad frames cannot flood the log.
"""

from __future__ import annotations

import time
from collections import Counter


class HealthCounters:
    """Accepted and rejected counts by reason, with per-reason warning rate limits."""

    def __init__(self, warn_period_s: float = 5.0, clock=time.monotonic):
        self.warn_period_s = warn_period_s
        self._clock = clock
        self.accepted = Counter()
        self.rejected = Counter()
        self._last_warned: dict[str, float] = {}

    def accept(self, kind: str = 'messages') -> None:
        self.accepted[kind] += 1

    def reject(self, reason: str) -> bool:
        """Count one rejection; True when a warning for this reason is due now."""
        self.rejected[reason] += 1
        now = self._clock()
        last = self._last_warned.get(reason)
        if last is None or now - last >= self.warn_period_s:
            self._last_warned[reason] = now
            return True
        return False

    @property
    def total_rejected(self) -> int:
        return sum(self.rejected.values())

    def snapshot(self) -> dict[str, str]:
        """Flat key/value view for a status message."""
        values = {f'accepted.{k}': str(v) for k, v in sorted(self.accepted.items())}
        values.update({f'rejected.{k}': str(v) for k, v in sorted(self.rejected.items())})
        values['rejected.total'] = str(self.total_rejected)
        return values

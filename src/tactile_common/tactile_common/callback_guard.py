"""Callbacks that cannot stop a node: an exception is counted and logged once per kind.

ROS-free. ``CallbackGuard.wrap(name, callback)`` returns a callable that runs
``callback``; an exception inside it is counted as ``rejected.internal_error`` in the
node's ``HealthCounters``, its traceback logged the first time that exception type is
seen in that callback (the next ones only counted, so a fault on every message cannot
flood the log), ``on_error`` is told, and the wrapper returns ``fallback(*args)``
(a service's response, for example) or None.
"""

from __future__ import annotations

import traceback

from .health import HealthCounters

REASON = 'internal_error'


class ErrorsOncePerKind:
    """Counts exceptions as ``internal_error`` and gives each kind's traceback only once.

    A kind is (where, exception type): the first of a kind is worth a log line, the next
    ones only a count, so a fault on every message cannot flood the log."""

    def __init__(self, health: HealthCounters):
        self.health = health
        self._seen: set = set()

    def record(self, where: str, error: Exception) -> str:
        """Count ``error``; its log line the first time its kind is seen, '' after that."""
        self.health.reject(REASON)
        kind = (where, type(error).__name__)
        if kind in self._seen:
            return ''
        self._seen.add(kind)
        trace = ''.join(traceback.format_exception(error)).rstrip()
        return (
            f'internal error in {where} (counted as {REASON}; further {kind[1]} there are '
            f'only counted): {trace}'
        )


class CallbackGuard:
    """Wraps a node's callbacks; ``log`` takes one line of text (e.g. a logger's ``error``)."""

    def __init__(self, health: HealthCounters, log, on_error=None):
        self.health = health
        self.log = log
        self.on_error = on_error  # (name, exception) -> None, e.g. end the work in progress
        self._errors = ErrorsOncePerKind(health)

    def wrap(self, name: str, callback, fallback=None):
        def guarded(*args):
            try:
                return callback(*args)
            except Exception as error:  # the point: no exception escapes
                self.record(name, error)
                return fallback(*args) if fallback else None

        return guarded

    def record(self, name: str, error: Exception) -> None:
        """Count one exception raised in ``name``, log it once per kind, then ``on_error``."""
        self._count(name, error)
        if self.on_error is not None:
            try:
                self.on_error(name, error)
            except Exception as second:  # recovery must not raise either
                self._count(f'{name} (recovery)', second)

    def _count(self, name: str, error: Exception) -> None:
        line = self._errors.record(name, error)
        if line:
            self.log(line)

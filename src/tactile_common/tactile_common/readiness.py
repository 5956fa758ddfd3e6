"""Which dependency of a tool is unavailable, since when and why (ROS-free).

The decision node and ``collect`` wait out a fault (a restarted controller, an unplugged camera,
a predictor without a model, a node that died) instead of burning through their work. Each
dependency is fed what its node says on ``~/status`` (``report``: '' when it can serve, else
why not) or what the tool checks itself (the Tap action server is there); a status-fed one is
missing too once nothing has been heard from it for ``silent_after_s``. ``missing()`` names what
is missing, why and since when; ``FaultWait`` bounds how long a tool waits for it.

A dependency never heard from counts as available (a graph whose nodes publish no status, test
fakes): only what was seen and then lost or refused holds the work back.

The status checks below read the key/values of the graph's own ``~/status`` messages, one
function per node kind, used by every tool that waits on them.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass


@dataclass(frozen=True)
class Missing:
    """A dependency that cannot serve now: ``reason``, missing since ``since`` (clock time)."""

    name: str
    reason: str
    since: float

    def text(self, now: float) -> str:
        return f'{self.name}: {self.reason} (for {max(0.0, now - self.since):.0f} s)'


@dataclass
class _Dependency:
    silent_after_s: float | None
    source: str
    heard_at: float | None = None
    problem: str = ''
    problem_since: float = 0.0


class Readiness:
    """The dependencies of a tool, each available or missing with the reason."""

    def __init__(self, clock=time.monotonic):
        self._clock = clock
        self._deps: dict[str, _Dependency] = {}
        #: Problems begun so far (a fault that came and went between two looks still counts).
        self.faults = 0

    def require(self, name: str, silent_after_s: float | None = None, source: str = '') -> None:
        """A dependency; with ``silent_after_s``, missing once it has been silent that long
        (``source`` names where it is heard, e.g. its status topic, for the reason)."""
        if silent_after_s is not None and not silent_after_s > 0:
            raise ValueError(f'{name}: silent_after_s must be > 0, got {silent_after_s}')
        self._deps[name] = _Dependency(silent_after_s, source)

    def report(self, name: str, problem: str = '') -> None:
        """What the dependency says now: '' when it can serve, else why it cannot."""
        dep = self._deps[name]
        now = self._clock()
        if problem and not dep.problem:
            dep.problem_since = now
            self.faults += 1
        dep.heard_at, dep.problem = now, problem

    def _silent(self, dep: _Dependency, now: float) -> bool:
        return (
            dep.silent_after_s is not None
            and dep.heard_at is not None
            and now - dep.heard_at > dep.silent_after_s
        )

    def missing(self) -> list[Missing]:
        """What cannot serve now, in the order the dependencies were required."""
        now = self._clock()
        out = []
        for name, dep in self._deps.items():
            if self._silent(dep, now):
                where = f' on {dep.source}' if dep.source else ''
                out.append(
                    Missing(
                        name,
                        f'silent: nothing heard{where} for {now - dep.heard_at:.0f} s '
                        '(is the node running?)',
                        dep.heard_at,
                    )
                )
            elif dep.problem:
                out.append(Missing(name, dep.problem, dep.problem_since))
        return out

    @property
    def ready(self) -> bool:
        return not self.missing()

    def summary(self) -> str:
        """'' when every dependency can serve, else what is missing, why and for how long."""
        now = self._clock()
        return '; '.join(m.text(now) for m in self.missing())


class FaultWait:
    """How long a tool has been held back by missing dependencies, against ``limit_s``.

    ``update(blocked)`` once per check: the seconds waited so far (0 when not blocked, and the
    count starts again at the next fault). ``exceeded`` once the wait is longer than the limit.
    """

    def __init__(self, limit_s: float, clock=time.monotonic):
        if not (limit_s > 0 and math.isfinite(limit_s)):
            raise ValueError(f'the fault wait must be a positive number of seconds, got {limit_s}')
        self.limit_s = limit_s
        self._clock = clock
        self.since: float | None = None
        self.faults = 0  # waits begun

    def update(self, blocked: bool) -> float:
        now = self._clock()
        if not blocked:
            self.since = None
            return 0.0
        if self.since is None:
            self.since = now
            self.faults += 1
        return now - self.since

    @property
    def exceeded(self) -> bool:
        return self.since is not None and self._clock() - self.since > self.limit_s


# -- what the graph's ~/status messages say ---------------------------------------------------


def bridge_problem(values: dict, message: str = '') -> str:
    """The bridge's ~/status: it can tap only while connected to the controller."""
    if str(values.get('connected', 'True')).strip().lower() == 'true':
        return ''
    return f'the bridge is not connected to the controller ({message or "no reason given"})'


def tracker_problem(values: dict, message: str = '') -> str:
    """The tracker's ~/status: taps need camera frames (``fps`` over its last status period)."""
    try:
        fps = float(values.get('fps', 'nan'))
    except ValueError:
        return ''
    if fps == 0.0:
        return 'the tracker receives no camera frames (camera unplugged or stopped?)'
    return ''


def predictor_problem(values: dict, message: str = '') -> str:
    """The predictor's ~/status: it answers taps only with models loaded."""
    if str(values.get('models_loaded', 'true')).strip().lower() == 'false':
        return f'the predictor has no model ({message or "no reason given"})'
    return ''


#: Messages of a failed tap that mean the robot was not there to tap, not that the target is bad.
ROBOT_UNAVAILABLE = (
    'not connected',
    'connection lost',
    'current pose unknown',
    'no Tap action server',
    'did not answer',
)


def robot_unavailable(message: str) -> bool:
    """Whether a failed tap's message says the robot was unavailable (a fault to wait out)."""
    return any(text in message for text in ROBOT_UNAVAILABLE)

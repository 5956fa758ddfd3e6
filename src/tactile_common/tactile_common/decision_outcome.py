"""The names of ``tactile_msgs/Decision``'s outcome codes, for everyone who reads decisions.

The codes are the message's own constants (``OUTCOME_LOCALISED``, ``OUTCOME_FLAT``,
``OUTCOME_GAVE_UP``), never copied. A decision decoded from a recording made before the
field existed has no ``outcome``: it reads from ``accepted`` (localised or gave up).
"""

from __future__ import annotations

from tactile_msgs.msg import Decision

#: How an episode may end: localised and flat are answers (accepted), gave_up is not.
OUTCOME_NAMES = ('localised', 'flat', 'gave_up')
#: name -> Decision.outcome code.
OUTCOME_CODES = {name: getattr(Decision, f'OUTCOME_{name.upper()}') for name in OUTCOME_NAMES}


def outcome_name(decision) -> str:
    """'localised', 'flat' or 'gave_up' of a Decision; ValueError for an unknown code."""
    code = getattr(decision, 'outcome', None)
    if code is None:
        return 'localised' if decision.accepted else 'gave_up'
    for name, value in OUTCOME_CODES.items():
        if code == value:
            return name
    raise ValueError(f'unknown Decision outcome code {code}')

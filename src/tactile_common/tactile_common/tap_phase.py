"""Phases of a tap, as tactile_msgs/TapEvent numbers them (ROS-free, for the cores)."""

from __future__ import annotations

import enum


class TapPhase(enum.IntEnum):
    """TapEvent.phase: STARTED, AT_DEPTH (frames now show the press), DONE, FAILED."""

    STARTED = 0
    AT_DEPTH = 1
    DONE = 2
    FAILED = 3


STARTED, AT_DEPTH, DONE, FAILED = TapPhase


def phase_name(phase: int) -> str:
    """'AT_DEPTH' for 1; the number itself for one no TapEvent defines."""
    try:
        return TapPhase(phase).name
    except ValueError:
        return str(phase)

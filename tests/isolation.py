"""What keeps test runs on one machine apart: ROS domain IDs per run, and free TCP ports.

ROS domain IDs are shifted per pytest run so that runs side by side never cross-talk.

Each test module names a base ID below ``SLOT_WIDTH``; ``domain(base)`` adds
the offset of the slot this run holds. tests/conftest.py claims the first
free slot at start-up with an exclusive lock file (released when the run's
process ends, however it ends) and passes it to subprocesses through
``TACTILE_TEST_DOMAIN_SLOT``. Fast DDS maps domain IDs to UDP ports up to 232.
"""

import fcntl
import os
import socket
import tempfile

SLOT_WIDTH = 58
SLOTS = 4  # 4 x 58 = 232 domain IDs
SLOT_VARIABLE = 'TACTILE_TEST_DOMAIN_SLOT'
_held = []


def claim_slot() -> int:
    """Hold the first free slot for the life of this process and return its number."""
    for slot in range(SLOTS):
        try:
            handle = open(
                os.path.join(tempfile.gettempdir(), f'tactile-test-domains-{slot}.lock'), 'a'
            )
        except OSError:  # e.g. another user's lock file
            continue
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            continue
        _held.append(handle)
        return slot
    raise RuntimeError(
        f'all {SLOTS} ROS test-domain slots are held by other pytest runs on this machine; '
        f'wait for one to end or set {SLOT_VARIABLE} to a slot you know is free'
    )


def domain(base: int) -> int:
    """The domain ID for ``base`` in this run's slot."""
    if not 0 < base < SLOT_WIDTH:
        raise ValueError(f'test domain bases are 1..{SLOT_WIDTH - 1}, got {base}')
    return base + SLOT_WIDTH * int(os.environ.get(SLOT_VARIABLE, '0'))


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now."""
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]

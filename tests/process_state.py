"""Whether a process a test started is still running, as the bring-up scripts judge it."""

from pathlib import Path


def running(pid: int) -> bool:
    """Is ``pid`` a live process? A zombie (exited, not yet collected by its parent: up.sh's
    nodes are reparented when up.sh exits) is not."""
    try:
        stat = Path(f'/proc/{pid}/stat').read_text()
    except OSError:
        return False
    return stat.rsplit(')', 1)[1].split()[0] not in ('Z', 'X')

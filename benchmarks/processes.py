"""Process handling the benchmarks share (importable: benchmarks/ is on sys.path when they run)."""

from __future__ import annotations

import signal
import subprocess


def stop_gently(process: subprocess.Popen, timeout: float = 10.0) -> int | None:
    """SIGINT, then SIGTERM; never SIGKILL first (Fast DDS leaks shared memory). Exit code."""
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            process.terminate()
            process.wait(timeout=timeout)
    return process.returncode

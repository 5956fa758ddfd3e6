"""Process handling the benchmarks share (importable: benchmarks/ is on sys.path when they run)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def under_env_sh(script: str) -> None:
    """Re-run ``script`` (the benchmark's ``__file__``) with its arguments under
    tactile_ws/env.sh when the workspace's ROS interfaces are not importable here (once: in
    the re-run, the ImportError is raised)."""
    try:
        import tactile_msgs.msg  # noqa: F401
    except ImportError:
        if os.environ.get('TACTILE_BENCHMARK_REEXEC'):
            raise
        os.environ['TACTILE_BENCHMARK_REEXEC'] = '1'
        command = f'source {ROOT}/tactile_ws/env.sh && exec python3 "$0" "$@"'
        os.execvp('bash', ['bash', '-c', command, script, *sys.argv[1:]])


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

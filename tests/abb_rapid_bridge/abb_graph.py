"""Start and stop the package's executables as subprocesses for the node tests."""

from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def executable(package: str, name: str) -> Path:
    return ROOT / 'install' / package / 'lib' / package / name


class Process:
    """One node process; stop() sends SIGINT, then SIGTERM, and waits (never SIGKILL first)."""

    def __init__(
        self, package: str, name: str, params: dict, domain_id: int, log_dir: Path, node_name=None
    ):
        args = [str(executable(package, name)), '--ros-args']
        if node_name:
            args += ['-r', f'__node:={node_name}']
        for key, value in params.items():
            args += ['-p', f'{key}:={value}']
        env = dict(
            os.environ,
            ROS_DOMAIN_ID=str(domain_id),
            ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
            PYTHONUNBUFFERED='1',
        )
        self.log_path = log_dir / f'{node_name or name}.log'
        self._log = open(self.log_path, 'w')
        self.proc = subprocess.Popen(args, env=env, stdout=self._log, stderr=subprocess.STDOUT)

    def log(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text()

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.terminate()
                self.proc.wait(timeout=10)
        if not self._log.closed:
            self._log.close()
        return self.proc.returncode

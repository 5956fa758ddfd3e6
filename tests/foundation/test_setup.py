"""tactile_ws/setup.sh is idempotent: a second run on a built workspace changes nothing."""

import os
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def snapshot(directory: Path) -> dict:
    """Path -> (size, mtime) of every file, without following the symlinked sources."""
    state = {}
    for path in directory.rglob('*'):
        if path.is_file() and not path.is_symlink():
            stat = path.stat()
            state[str(path)] = (stat.st_size, stat.st_mtime_ns)
    return state


def run_setup():
    return subprocess.run(
        ['bash', str(ROOT / 'tactile_ws/setup.sh')],
        capture_output=True,
        text=True,
        timeout=1800,
        env={k: v for k, v in os.environ.items() if k != 'AMENT_PREFIX_PATH'},
    )


def test_second_run_changes_nothing():
    first = run_setup()  # brings the workspace up to date if anything changed
    assert first.returncode == 0, first.stdout + first.stderr
    before_install, before_venv = snapshot(ROOT / 'install'), snapshot(ROOT / '.venv' / 'share')
    second = run_setup()
    assert second.returncode == 0, second.stdout + second.stderr
    assert 'up to date (nothing to do)' in second.stdout
    assert snapshot(ROOT / 'install') == before_install
    assert snapshot(ROOT / '.venv' / 'share') == before_venv


def test_a_failing_step_is_named(tmp_path):
    """A broken pin must stop set-up loudly with the step that failed."""
    clone = tmp_path / 'ws'
    (clone / 'tactile_ws').mkdir(parents=True)
    (clone / 'src').mkdir()
    script = (ROOT / 'tactile_ws/setup.sh').read_text()
    (clone / 'tactile_ws/setup.sh').write_text(script)
    (clone / 'tactile_ws/requirements.txt').write_text('this-is-not==a valid requirement line\n')
    result = subprocess.run(
        ['bash', str(clone / 'tactile_ws/setup.sh')],
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, 'PYTHON': 'python3'},
    )
    assert result.returncode != 0
    assert 'setup FAILED at step: install pinned packages' in result.stderr

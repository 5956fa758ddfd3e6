"""benchmarks/correspondence.py runs as a plain command, without the ROS environment."""

import json
import os
import subprocess

import pytest

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), '..', '..'))
pytest.importorskip('sim_tactip.sim', reason='sim_tactip is not built')


def test_benchmark_runs_and_ends_with_its_figures_as_json():
    env = {'PATH': '/usr/bin:/bin', 'HOME': os.environ.get('HOME', '/tmp')}
    result = subprocess.run(
        [
            os.path.join(REPO, '.venv', 'bin', 'python'),
            os.path.join(REPO, 'benchmarks', 'correspondence.py'),
            '--frames',
            '30',
            '--quiet',
        ],
        env=env,
        cwd='/',
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    figures = json.loads(result.stdout.strip().splitlines()[-1])
    assert figures['frames'] == 30
    ours, baseline = figures['correspondence'], figures['baseline_gated']
    assert ours['matched_correct_pct'] > baseline['matched_correct_pct']
    assert ours['cpu_ms_median'] > 0 and baseline['wrong_pairs'] > 0

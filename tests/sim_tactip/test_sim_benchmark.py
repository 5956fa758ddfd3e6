"""benchmarks/sim_throughput.py runs as a plain command, without the ROS environment."""

import json
import os
import subprocess

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), '..', '..'))


def test_benchmark_runs_without_sourcing_the_workspace():
    env = {'PATH': '/usr/bin:/bin', 'HOME': os.environ.get('HOME', '/tmp')}
    result = subprocess.run(
        [
            os.path.join(REPO, '.venv', 'bin', 'python'),
            os.path.join(REPO, 'benchmarks', 'sim_throughput.py'),
            '--quick',
        ],
        env=env,
        cwd='/',
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    figures = json.loads(result.stdout.strip().splitlines()[-1])
    assert figures['quick'] is True and figures['generate_dataset_taps'] == 1800
    assert figures['fast_path_taps_per_s'] > 0 and figures['render_frames_per_s'] > 0

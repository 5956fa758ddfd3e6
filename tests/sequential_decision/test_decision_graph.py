"""The closed loop as processes: the whole simulated graph, predictor and decision node included.

Integration: tiny models are trained on a small simulated data set; up.sh --sim --speed max
brings up sim_controller, sim_camera, tracker, bridge, predictor and decision on simulated
time (the motion costs almost no wall time, and the lock-step gives each tap its frames at
the bridge's default dwell however loaded the machine); the episodes CLI runs episodes
through /decision/start; each ends in a Decision (accepted within stated error bounds, or
given up with a reason). The simulated controller drops the connection during a tap
(fault injection); that episode ends in a retry or a stated give-up and
the next ones still complete. down.sh leaves nothing running.
"""

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from isolation import domain, free_port
from process_state import running

ROOT = Path(__file__).resolve().parents[2]
EPISODES = 3
#: Stated bounds for one accepted decision with the test's tiny models (mm, deg).
MAX_POSITION_ERROR_MM = 6.0
MAX_ORIENTATION_ERROR_DEG = 20.0


def sh(cmd, env, timeout):
    command = f'source {ROOT}/tactile_ws/env.sh && {cmd}'
    return subprocess.run(
        ['bash', '-c', command], env=env, capture_output=True, text=True, timeout=timeout
    )


@pytest.fixture(scope='module')
def models(tmp_path_factory):
    """Three small MDNs and their ambiguity map, trained on 9 x 150 simulated taps."""
    from mdn_perception.data import load_xy
    from mdn_perception.model_file import save_model
    from mdn_perception.training import TrainConfig, train_model
    from sequential_decision.ambiguity import AmbiguityMap
    from tactile_common.dataset import load_dataset

    torch.set_num_threads(1)
    folder = tmp_path_factory.mktemp('models')
    data = folder / 'train.h5'
    env = {**os.environ, 'OMP_NUM_THREADS': '1'}
    made = sh(
        f'ros2 run sim_tactip generate_dataset --stimuli 1-9 --taps-per-stimulus 150 '
        f'--seed 5 --out {data}',
        env,
        120,
    )
    assert made.returncode == 0, made.stderr
    trained = {}
    for quantity in ('position', 'orientation', 'curvature'):
        x, y = load_xy(data, quantity)
        config = TrainConfig(hidden_layers=2, units=64, epochs=40, patience=10, seed=1)
        trained[quantity], _ = train_model(config, x, y, quantity, progress=False)
        save_model(trained[quantity], folder / f'{quantity}.pt')
    taps = load_dataset(data)
    AmbiguityMap.from_models(
        trained,
        np.asarray(taps.displacement, np.float32),
        taps.position_mm,
        taps.lroc,
        taps.orientation_deg,
    ).save(folder / 'ambiguity.json')
    data.unlink()  # the predictor loads every file of the folder it is given
    return folder


def graph_params(tmp_path: Path, models: Path) -> Path:
    params = yaml.safe_load((ROOT / 'tactile_ws/params/graph.yaml').read_text())
    port = free_port()
    params['sim_controller'] = {
        # The 20th command since start falls in the first episode's taps: the connection
        # drops half-way through a move.
        'ros__parameters': {'port': port, 'fault.drop_on_command': 20}
    }
    params['bridge'] = {
        'ros__parameters': {
            'port': port,
            'pose_rate': 0.2,
            'travel_speed': 0.05,
            'tap_speed': 0.02,
        }
    }
    params['predictor'] = {'ros__parameters': {'models': str(models)}}
    params['decision'] = {
        'ros__parameters': {
            'policy': 'fused',
            'ambiguity_map': str(models / 'ambiguity.json'),
            'fused_threshold.position': 2.5,
            'fused_threshold.orientation': 4.5,
            'max_taps': 4,
            'retry_delay_s': 1.5,
            'max_tap_retries': 3,  # 1.5 + 3 + 6 s: the bridge reconnects at its pose_rate
            'seed': 7,
        }
    }
    path = tmp_path / 'graph.yaml'
    path.write_text(yaml.safe_dump(params))
    return path


def test_episodes_through_the_whole_graph_with_a_controller_drop(tmp_path, models):
    env = {
        **os.environ,
        'ROS_DOMAIN_ID': str(domain(48)),
        'TACTILE_RUNS_DIR': str(tmp_path / 'runs'),
        'OMP_NUM_THREADS': '1',
    }
    current = tmp_path / 'runs' / 'current'
    pids = {}
    try:  # down.sh runs however the bring-up ends, a timed-out up.sh included
        up = subprocess.run(
            [
                'bash',
                str(ROOT / 'tactile_ws/up.sh'),
                '--sim',
                '--speed',
                'max',
                '--params',
                str(graph_params(tmp_path, models)),
            ],
            env=env,
            capture_output=True,
            text=True,
            timeout=180,
        )
        assert up.returncode == 0, up.stdout + up.stderr
        pids = {p.stem: int(p.read_text()) for p in current.glob('*.pid')}
        assert {'predictor', 'decision'} <= set(pids), pids
        run = sh(
            f'ros2 run sequential_decision episodes --count {EPISODES} --timeout 240', env, 300
        )
    finally:
        down = subprocess.run(
            ['bash', str(ROOT / 'tactile_ws/down.sh')],
            env=env,
            capture_output=True,
            text=True,
            timeout=90,
        )
    assert down.returncode == 0, down.stdout + down.stderr
    still = {name: pid for name, pid in pids.items() if running(pid)}
    assert not still, f'still running after down.sh: {still}'
    assert 'SIGKILL' not in down.stdout + down.stderr
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-2000:]
    summary = json.loads(run.stdout.strip().splitlines()[-1])
    assert summary['episodes'] == EPISODES  # every episode ended in a decision
    for result in summary['results']:
        assert result['accepted'] or result['reason'].split(': ', 1)[1], result
        if result['outcome'] == 'localised':  # a flat call claims no position
            assert abs(result['errors']['position']) <= MAX_POSITION_ERROR_MM, result
            assert abs(result['errors']['orientation']) <= MAX_ORIENTATION_ERROR_DEG, result
    assert summary['accepted'] >= 1, run.stdout[-4000:]
    # The dropped connection failed a tap; the episode retried it or gave up saying so.
    decision_log = (current / 'decision.log').read_text()
    signs = ('connection lost', 'current pose unknown', 'no tap result')
    assert any(sign in decision_log for sign in signs), decision_log
    assert summary['failures'] >= 1
    assert summary['latency']['observation_to_prediction']['n'] >= 1

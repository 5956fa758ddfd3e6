"""Launch-free bring-up of the simulated graph, one tap through it, and a clean stop.

Integration: up.sh --sim starts sim_controller, sim_camera, tracker and bridge
with `ros2 run`; a tap commanded through the bridge reaches the tracker as a
TapObservation with the same tap_id; --record writes the session to MCAP,
and replaying it through camera_node into a fresh tracker gives the same
observation; down.sh leaves no process and no orphaned Fast DDS
shared-memory segment behind.
"""

import os
import re
import signal
import socket
import subprocess
import time
from pathlib import Path

import pytest
import yaml
from isolation import domain, free_port
from process_state import running

ROOT = Path(__file__).resolve().parents[2]
DOMAIN = str(domain(56))
SIM_NODES = ['sim_controller', 'sim_camera', 'tracker', 'bridge', 'predictor']
TAP_WINDOW_S = 1.0  # time at depth, and the tracker's window for a tap's frames


def shm_segments() -> set:
    return set(os.listdir('/dev/shm'))


def mapped_shm() -> set:
    """Names of /dev/shm files some live process has mapped or open."""
    names = set()
    for proc in Path('/proc').iterdir():
        if not proc.name.isdigit():
            continue
        try:
            for line in (proc / 'maps').read_text().splitlines():
                if '/dev/shm/' in line:
                    names.add(line.rsplit('/dev/shm/', 1)[1].split(' ')[0])
            for fd in (proc / 'fd').iterdir():
                target = os.readlink(fd)
                if target.startswith('/dev/shm/'):
                    names.add(target[len('/dev/shm/') :])
        except OSError:
            continue
    return names


@pytest.fixture
def env(tmp_path):
    return {**os.environ, 'ROS_DOMAIN_ID': DOMAIN, 'TACTILE_RUNS_DIR': str(tmp_path / 'runs')}


def run(cmd, env, timeout=120, check=True):
    result = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)
    if check:
        assert result.returncode == 0, f'{cmd} failed:\n{result.stdout}\n{result.stderr}'
    return result


def sim_graph_nodes() -> list:
    """Names of the nodes graph.conf starts with --sim (whatever other packages registered)."""
    lines = (ROOT / 'tactile_ws/graph.conf').read_text().splitlines()
    rows = [line.split() for line in lines if line.strip() and not line.lstrip().startswith('#')]
    return [row[0] for row in rows if row[1] in ('sim', 'both')]


def untrained_models(folder: Path) -> Path:
    """One small MDN per quantity, barely trained on random displacements: enough for the
    predictor to start and answer (this test is about the bring-up, not about predictions).
    The displacements span +/-30 px, so a real tap is inside the range the predictor accepts
    (the training inputs' spread, stored in the model file)."""
    import numpy as np
    import torch
    from mdn_perception.model_file import save_model
    from mdn_perception.training import TrainConfig, train_model

    torch.set_num_threads(1)
    folder.mkdir()
    rng = np.random.default_rng(0)
    x = rng.uniform(-30, 30, size=(300, 254)).astype(np.float32)
    config = TrainConfig(hidden_layers=1, units=8, epochs=1, patience=1, seed=0)
    for quantity, y in (
        ('position', rng.uniform(-15, 15, 300)),
        ('orientation', rng.uniform(-90, 90, 300)),
        ('curvature', rng.uniform(0, 2, 300)),
    ):
        model, _ = train_model(config, x, y, quantity, progress=False)
        save_model(model, folder / f'{quantity}.pt')
    return folder


def graph_params_on_a_free_port(tmp_path: Path, port=None, models=None) -> Path:
    """The graph's parameter file with controller and bridge on a free port, not the lab's 5000,
    and the predictor's models at ``models`` (default: untrained ones made here)."""
    params = yaml.safe_load((ROOT / 'tactile_ws/params/graph.yaml').read_text())
    port = port or free_port()
    for node in ('sim_controller', 'bridge'):
        params[node] = {'ros__parameters': {'port': port}}
    # 1 s at depth for the tracker's 5 frames: the camera rate the test accepts (> 5 Hz). On a
    # machine loaded 10 times over, 30 Hz fell to ~6 Hz and the default 0.25 s held 2 frames.
    params['bridge']['ros__parameters']['dwell'] = TAP_WINDOW_S
    params['tracker'] = {'ros__parameters': {'tap_window_s': TAP_WINDOW_S}}
    if 'predictor' in sim_graph_nodes():
        models = models or untrained_models(tmp_path / 'models')
        params['predictor'] = {'ros__parameters': {'models': str(models)}}
    path = tmp_path / 'graph.yaml'
    path.write_text(yaml.safe_dump(params))
    return path


def started_pids(up_stdout: str) -> dict:
    """name -> pid of every process up.sh said it started."""
    return {
        name: int(pid)
        for name, pid in re.findall(r'^  (\w+): started \(.*?pid (\d+)', up_stdout, re.M)
    }


def assert_all_gone(pids: dict, settle_s: float = 5.0):
    deadline = time.monotonic() + settle_s
    alive = pids
    while alive and time.monotonic() < deadline:
        time.sleep(0.2)
        alive = {name: pid for name, pid in alive.items() if running(pid)}
    assert not alive, f'still running: {alive}'


def test_up_with_no_model_brings_up_every_node_and_the_predictor_says_so(env, tmp_path):
    """A fresh clone has no models/: the graph still comes up whole (issue 19)."""
    params = graph_params_on_a_free_port(tmp_path, models=tmp_path / 'no-models-yet')
    up_sh = ['bash', str(ROOT / 'tactile_ws/up.sh'), '--sim', '--timeout', '120']
    up = run([*up_sh, '--params', str(params)], env, timeout=240)
    pids = started_pids(up.stdout)
    try:
        assert set(pids) == set(sim_graph_nodes()), up.stdout
        assert f'all {len(pids)} nodes are up with their topics' in up.stdout, up.stdout
        status = run(['bash', str(ROOT / 'tactile_ws/status.sh')], env, timeout=60).stdout
        for name in pids:
            assert f'{name}: alive' in status, status
        predictor = re.search(r'^  predictor +(.*)$', status, re.M)
        assert predictor and predictor.group(1).startswith('WARN no model'), status
        assert 'no-models-yet is missing' in predictor.group(1)
        assert 'tactile_ws/demo.sh trains models/' in predictor.group(1)
    finally:
        down = run(['bash', str(ROOT / 'tactile_ws/down.sh')], env, timeout=120, check=False)
    assert down.returncode == 0 and 'SIGKILL' not in down.stdout + down.stderr, down.stdout
    assert_all_gone(pids)


def test_a_failed_bring_up_names_the_node_and_stops_the_rest_unless_keep_partial(env, tmp_path):
    """The controller's port is taken (as by a graph left running): sim_controller exits, up.sh
    says so with its exit code and log, and stops the others; --keep-partial keeps them."""
    with socket.socket() as squatter:
        squatter.bind(('127.0.0.1', 0))
        squatter.listen(1)
        port = squatter.getsockname()[1]
        params = graph_params_on_a_free_port(tmp_path, port, models=tmp_path / 'none')
        up_sh = ['bash', str(ROOT / 'tactile_ws/up.sh'), '--sim', '--params', str(params)]

        failed = run([*up_sh, '--timeout', '120'], env, timeout=240, check=False)
        pids = started_pids(failed.stdout)
        assert set(pids) == set(sim_graph_nodes()), failed.stdout
        assert failed.returncode == 1, failed.stdout + failed.stderr
        assert re.search(r'sim_controller FAILED: exited with code [1-9]', failed.stderr)
        assert f'cannot listen on 127.0.0.1:{port}' in failed.stderr, failed.stderr
        assert f'stopping the {len(pids)} processes it started' in failed.stderr
        assert_all_gone(pids, settle_s=0.5)  # up.sh returned after they had exited
        assert 'nothing to stop' in run(['bash', str(ROOT / 'tactile_ws/down.sh')], env).stdout

        kept = run([*up_sh, '--timeout', '120', '--keep-partial'], env, timeout=240, check=False)
        pids = started_pids(kept.stdout)
        try:
            assert kept.returncode == 1 and 'sim_controller FAILED' in kept.stderr, kept.stderr
            assert '--keep-partial: the nodes still alive keep running' in kept.stderr
            others = {name: pid for name, pid in pids.items() if name != 'sim_controller'}
            assert others and all(running(pid) for pid in others.values()), kept.stderr
            status = run(['bash', str(ROOT / 'tactile_ws/status.sh')], env, check=False)
            assert status.returncode == 1 and 'sim_controller: DEAD' in status.stdout
            again = run(up_sh, env, check=False)
            assert again.returncode == 1 and 'a graph is already running' in again.stderr
        finally:
            down = run(['bash', str(ROOT / 'tactile_ws/down.sh')], env, timeout=120, check=False)
        assert down.returncode == 0 and 'SIGKILL' not in down.stdout + down.stderr, down.stdout
        assert_all_gone(pids)


def test_up_tap_status_down(env, tmp_path):
    before = shm_segments()
    up = run(
        [
            'bash',
            str(ROOT / 'tactile_ws/up.sh'),
            '--sim',
            '--record',
            '--timeout',
            '120',
            '--params',
            str(graph_params_on_a_free_port(tmp_path)),
        ],
        env,
        timeout=180,
    )
    try:
        expected = len(sim_graph_nodes()) + 1  # and the recorder
        assert f'all {expected} nodes are up with their topics' in up.stdout, up.stdout
        current = tmp_path / 'runs' / 'current'
        pids = {
            name: int((current / f'{name}.pid').read_text()) for name in SIM_NODES + ['recorder']
        }

        status = run(['bash', str(ROOT / 'tactile_ws/status.sh')], env, timeout=60).stdout
        for name in SIM_NODES:
            assert f'{name}: alive' in status
        image_rate = float(re.search(r'/tactip/image_raw\s+([0-9.]+) Hz', status).group(1))
        assert image_rate > 5.0, status  # 30 Hz nominal; a loaded CI machine may drop some

        echo = subprocess.Popen(
            ['ros2', 'topic', 'echo', '/tactip/tap', '--once', '--timeout', '30'],
            env=env,
            stdout=subprocess.PIPE,
            text=True,
        )
        tap = run(
            [
                'ros2',
                'run',
                'abb_rapid_bridge',
                'tap',
                '--stimulus',
                '5',
                '--position-mm',
                '1',
                '--orientation-deg',
                '20',
            ],
            env,
            timeout=60,
        )
        tap_id = int(re.search(r'tap_id (\d+) succeeded', tap.stdout).group(1))
        out, _ = echo.communicate(timeout=120)  # discovery, then its own 30 s
        observation = yaml.safe_load(out.split('---\n')[0])
        live_displacement = full_tap_displacement(current / 'graph.mcap.partial', tap_id)
        assert observation['tap_id'] == tap_id
        assert observation['n_markers'] == 127
        assert observation['frames_averaged'] == 5
        assert len(observation['displacement']) == 129  # 128 shown, then the truncation mark
        assert (
            max(abs(v) for v in observation['displacement'][:128]) > 1.0
        )  # pressed: markers moved
        pose = observation['sensor_pose'][
            'position'
        ]  # the bridge's pose at depth: 1 mm across, 4 mm deep
        assert (
            abs(pose['x'] - 0.001) < 1e-4
            and abs(pose['y']) < 1e-4
            and abs(pose['z'] - 0.006) < 1e-4
        )
    finally:
        down = run(['bash', str(ROOT / 'tactile_ws/down.sh')], env, timeout=60, check=False)
    assert down.returncode == 0, down.stdout + down.stderr
    still = {name: pid for name, pid in pids.items() if running(pid)}
    assert not still, f'still running after down.sh: {still}'
    assert_recorded(current / 'graph.mcap', tap_id)
    assert_replay_reproduces_the_tap(current / 'graph.mcap', tap_id, live_displacement, env)
    assert 'SIGKILL' not in down.stdout + down.stderr
    assert not lasting_orphans(before), 'shared-memory segments left behind'


def lasting_orphans(before: set, settle_s: float = 3.0) -> list:
    """Orphaned segments that stay orphaned for ``settle_s`` (a process still exiting elsewhere is
    not a leak)."""
    deadline = time.monotonic() + settle_s
    orphaned = orphaned_segments(before)
    while orphaned and time.monotonic() < deadline:
        time.sleep(0.2)
        orphaned = [name for name in orphaned_segments(before) if name in orphaned]
    return orphaned


def orphaned_segments(before: set) -> list:
    """New /dev/shm entries that nothing uses any more.

    Other processes on the machine (other tests) may be creating segments at
    the same time; theirs are mapped by a live process. A port's mutex
    semaphore is opened only briefly, so it counts as in use while its port
    segment still exists.
    """
    now = shm_segments()
    in_use = mapped_shm()
    orphaned = []
    for name in sorted(now - before - in_use):
        port = re.fullmatch(r'sem\.(fastrtps_port\d+)_mutex', name)
        if port and port.group(1) in now:
            continue
        orphaned.append(name)
    return orphaned


def assert_recorded(path: Path, tap_id: int):
    """up.sh --record wrote a complete MCAP: images, tap events, the observation and prediction."""
    from rclpy.serialization import deserialize_message
    from tactip_driver.mcap_io import McapRecording

    from tactile_msgs.msg import TactilePrediction, TapObservation

    recording = McapRecording(str(path))
    assert recording.complete
    messages = list(recording.messages())
    topics = {m.topic for m in messages}
    assert {'/tactip/image_raw', '/robot/tap_event', '/tactip/tap', '/robot/pose'} <= topics, (
        topics
    )
    taps = [
        deserialize_message(m.data, TapObservation) for m in messages if m.topic == '/tactip/tap'
    ]
    assert [tap.tap_id for tap in taps] == [tap_id]
    predictions = [
        deserialize_message(m.data, TactilePrediction)
        for m in messages
        if m.topic == '/tactip/prediction'
    ]
    # The predictor (default models/) answered that tap with one estimate per quantity.
    assert [p.tap_id for p in predictions] == [tap_id]
    assert [e.name for e in predictions[0].estimates] == ['position', 'orientation', 'curvature']
    assert predictions[0].header.stamp == taps[0].header.stamp


def full_tap_displacement(path: Path, tap_id: int):
    """The whole 254-vector of a tap, read from the recording (echo truncates it)."""
    import numpy as np
    from rclpy.serialization import deserialize_message
    from tactip_driver.mcap_io import McapRecording

    from tactile_msgs.msg import TapObservation

    def read():
        for message in McapRecording(str(path)).messages(['/tactip/tap']):
            tap = deserialize_message(message.data, TapObservation)
            if tap.tap_id == tap_id:
                return np.array(tap.displacement)
        return None

    deadline = time.monotonic() + 10  # the recorder flushes once a second
    while (displacement := read()) is None and time.monotonic() < deadline:
        time.sleep(0.5)
    assert displacement is not None, f'tap {tap_id} not in the recording'
    return displacement


def assert_replay_reproduces_the_tap(path: Path, tap_id: int, live, env):
    """Record -> replay: camera_node replays the recording into a fresh tracker; the same tap comes
    out."""
    import numpy as np

    replay_env = {**env, 'ROS_DOMAIN_ID': str(domain(57))}
    echo = subprocess.Popen(
        ['ros2', 'topic', 'echo', '/tactip/tap', '--once', '--full-length', '--timeout', '60'],
        env=replay_env,
        stdout=subprocess.PIPE,
        text=True,
    )
    nodes = [
        subprocess.Popen(
            [
                *('ros2', 'run', 'marker_tracker', 'tracker_node', '--ros-args', '-p'),
                f'tap_window_s:={TAP_WINDOW_S}',
            ],
            env=replay_env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    ]
    time.sleep(
        2.0
    )  # the tracker subscribes before the first replayed frame, so it sees the no-contact start
    nodes.append(
        subprocess.Popen(
            [
                'ros2',
                'run',
                'tactip_driver',
                'camera_node',
                '--ros-args',
                '-p',
                f'source:={path}',
                '-p',
                'replay_rate:=2.0',
                '-p',
                "replay_topics:=['/robot/tap_event', '/robot/pose']",
            ],
            env=replay_env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    )
    try:
        out, _ = echo.communicate(timeout=120)
    finally:
        for node in nodes:
            node.send_signal(signal.SIGINT)
        for node in nodes:
            assert node.wait(timeout=20) == 0
    replayed = yaml.safe_load(out.split('---\n')[0])
    assert replayed['tap_id'] == tap_id and replayed['frames_averaged'] == 5
    difference = np.array(replayed['displacement']) - live
    # The same five frames go into both averages, so their noise cancels. The
    # no-contact references differ: the live tracker fixed its own from frames
    # before the recording began, each the mean of 5 noisy frames (0.8 px per
    # frame), so the two differ by about 0.8 / sqrt(5) * sqrt(2) = 0.5 px RMS.
    assert np.sqrt(np.mean(difference**2)) < 0.8, difference
    assert np.corrcoef(replayed['displacement'], live)[0, 1] > 0.99


def test_up_refuses_a_second_graph_and_down_is_safe_when_nothing_runs(env):
    assert 'nothing to stop' in run(['bash', str(ROOT / 'tactile_ws/down.sh')], env).stdout
    bad = run(['bash', str(ROOT / 'tactile_ws/up.sh'), '--bogus'], env, check=False)
    assert bad.returncode == 2 and "unknown argument '--bogus'" in bad.stderr
    missing = run(
        ['bash', str(ROOT / 'tactile_ws/up.sh'), '--params', '/nonexistent/p.yaml'],
        env,
        check=False,
    )
    assert missing.returncode == 2


def test_graph_probe_counts_a_zombie_as_exited():
    """up.sh's nodes are its children: one that died stays a zombie until up.sh collects it,
    and the wait must still see it as gone (kill -0 alone would not)."""
    from tactile_common.bringup import process_exited

    sleeper = subprocess.Popen(['sleep', '30'])
    quitter = subprocess.Popen(['true'])
    try:
        deadline = time.monotonic() + 10
        while running(quitter.pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert Path(f'/proc/{quitter.pid}').exists()  # not collected yet: a zombie
        assert process_exited(quitter.pid)
        assert not process_exited(sleeper.pid)
    finally:
        sleeper.terminate()
        sleeper.wait()
        quitter.wait()
    assert process_exited(quitter.pid)

"""decision_node waits out a fault (decision_support's fake rig plus a fake /bridge/status):
no episode starts while the robot is missing, the episode in flight retries once it is back
without counting the fault's attempt, and past fault_wait_s the running and queued episodes
are given up, once, with what was missing."""

import pytest
from decision_support import make_rig, start
from isolation import domain


@pytest.fixture(autouse=True)
def _domain(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(domain(45)))


class BridgeStatus:
    """/bridge/status at 10 Hz, connected or not as the test says."""

    def __init__(self, ros, rig, connected=True):
        from diagnostic_msgs.msg import DiagnosticStatus
        from tactile_common.node_support import status_message
        from tactile_common.qos import STATUS_QOS

        self.connected = connected
        self.decision_status = {}
        pub = rig.node.create_publisher(DiagnosticStatus, '/bridge/status', STATUS_QOS)

        def publish():
            text = 'connected' if self.connected else 'not connected: connection refused'
            pub.publish(status_message('bridge', 'ok', text, {'connected': self.connected}))

        rig.node.create_timer(0.1, publish)
        rig.node.create_subscription(
            DiagnosticStatus,
            '/decision/status',
            lambda m: self.decision_status.update({kv.key: kv.value for kv in m.values}),
            STATUS_QOS,
        )


def waiting_for(status, text):
    return lambda: text in status.decision_status.get('waiting_for', '')


def test_no_episode_starts_while_the_robot_is_missing_and_all_go_on_after(ros):
    fake = make_rig(ros)
    bridge = BridgeStatus(ros, fake, connected=False)
    ros.wait_for(lambda: 'robot' in fake.decision.readiness.summary(), timeout=10)
    assert start(ros, fake, episodes=2).accepted
    ros.wait_for(waiting_for(bridge, 'robot: the bridge is not connected'), timeout=10)
    assert fake.goals == [] and fake.decisions == []
    bridge.connected = True
    ros.wait_for(lambda: len(fake.decisions) == 2, timeout=30)
    assert all(d.accepted for d in fake.decisions) and len(fake.goals) == 2
    ros.wait_for(lambda: bridge.decision_status.get('count.fault_waits') == '1', timeout=10)


def test_the_tap_in_flight_at_the_fault_is_retried_when_the_robot_is_back_uncounted(ros):
    fake = make_rig(ros, max_tap_retries=0)
    bridge = BridgeStatus(ros, fake)

    def controller_goes_away(rig, tap_id):
        if tap_id == 1:
            bridge.connected = False

    fake.on_goal = controller_goes_away
    fake.fail_taps = {1}  # 'connection lost during the move ...'
    start(ros, fake)
    ros.wait_for(waiting_for(bridge, 'robot'), timeout=10)
    assert fake.decisions == []  # with no retries left, the fault's attempt is not counted
    bridge.connected = True
    ros.wait_for(lambda: fake.decisions, timeout=30)
    assert fake.decisions[0].accepted, fake.decisions[0].reason
    assert list(fake.decisions[0].tap_ids) == [2] and len(fake.goals) == 2


def test_a_fault_longer_than_fault_wait_gives_up_the_episodes_once_with_the_reason(ros):
    fake = make_rig(ros, fault_wait_s=2.0)
    bridge = BridgeStatus(ros, fake)

    def controller_dies(rig, tap_id):
        bridge.connected = False  # and stays away

    fake.on_goal = controller_dies
    fake.fail_taps = {1}
    start(ros, fake, episodes=3)
    ros.wait_for(lambda: len(fake.decisions) == 3, timeout=30)
    for decision in fake.decisions:
        assert not decision.accepted
        assert 'waited 2 s (fault_wait_s) for: robot: the bridge is not connected' in (
            decision.reason
        )
    assert 'before its first tap' in fake.decisions[2].reason
    assert len(fake.goals) == 1  # nothing more was sent while the robot was away
    # Back: the node takes new episodes again.
    bridge.connected = True
    fake.on_goal = None
    ros.wait_for(lambda: not fake.decision.readiness.missing(), timeout=10)
    start(ros, fake)
    ros.wait_for(lambda: len(fake.decisions) == 4, timeout=30)
    assert fake.decisions[3].accepted


def test_the_episodes_cli_says_when_the_decision_node_dies_mid_run(ros, tmp_path):
    """The decision node (a process) is stopped while its episode waits on a bridge that never
    answers: the CLI says it died, names the undecided episodes and exits 1."""
    import os
    import signal
    import subprocess
    import sys
    from pathlib import Path

    from decision_support import SCENE, FakeRig
    from tactile_common.plate import Plate

    fake = FakeRig(ros, Plate.load(SCENE))
    fake.mode = 'hang'
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    root = Path(__file__).resolve().parents[2]
    decision = subprocess.Popen(
        [
            str(root / 'install/sequential_decision/lib/sequential_decision/decision_node'),
            '--ros-args',
            '-r',
            '__node:=decision',
            '-p',
            f'scene:={SCENE}',
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    cli = subprocess.Popen(
        [
            sys.executable,
            '-m',
            'sequential_decision.episodes_cli',
            '--count',
            '3',
            '--status-silence',
            '3',
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        ros.wait_for(lambda: fake.hung, timeout=60)  # the first episode's goal is out
        decision.send_signal(signal.SIGINT)
        decision.wait(timeout=30)
        out, _ = cli.communicate(timeout=60)
    finally:
        for process in (cli, decision):
            if process.poll() is None:
                process.terminate()
                process.wait(timeout=10)
    assert cli.returncode == 1, out
    assert 'the decision node /decision died mid-run' in out, out
    assert 'episodes 1 to 3 were not decided' in out and 'Traceback' not in out, out

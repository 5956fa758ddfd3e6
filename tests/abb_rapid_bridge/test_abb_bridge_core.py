"""Bridge core against the simulated controller: limits before bytes, taps, faults, reconnects."""

import math
import socket
import threading

import numpy as np
import pytest
from abb_rapid_bridge.safety import Limits, LimitViolation
from abb_rapid_bridge.sim_core import Faults, KinematicArm, SimController, parse_codes
from abb_rapid_bridge.transforms import Frame

from abb_rapid_bridge import bridge_core as bc
from abb_rapid_bridge import client as rc
from abb_rapid_bridge import transforms

LIMITS = Limits(
    box=(-0.25, 0.25, -0.10, 0.10, 0.005, 0.10),
    max_tilt=math.radians(2.0),
    yaw_min=-1.75,
    yaw_max=1.75,
    max_speed=0.2,
    max_angular_speed=3.0,
)
SIM_BOX = (-0.3, 0.3, -0.2, 0.2, 0.003, 0.3)
FAST = bc.TapSettings(dwell=0.05, tap_speed=0.1, travel_speed=0.2)


class CountingSocket:
    """A real socket that counts every byte handed to it for sending."""

    def __init__(self, sock):
        self._sock = sock
        self.sent = 0

    def sendall(self, data):
        self.sent += len(data)
        return self._sock.sendall(data)

    def send(self, data):
        n = self._sock.send(data)
        self.sent += n
        return n

    def __getattr__(self, name):
        return getattr(self._sock, name)


class CountingFactory:
    def __init__(self):
        self.sockets = []

    def __call__(self, host, port, timeout):
        s = CountingSocket(socket.create_connection((host, port), timeout=timeout))
        self.sockets.append(s)
        return s

    @property
    def sent(self):
        return sum(s.sent for s in self.sockets)


def start_sim(faults=None, start=(0.0, 0.0, 0.030)):
    arm = KinematicArm(Frame(start, transforms.IDENTITY), SIM_BOX, linear_speed=0.2)
    return SimController(arm, port=0, faults=faults).start()


def make_bridge(server, factory=None, reply_timeout=1.0, **kwargs):
    client = rc.RapidClient(
        '127.0.0.1',
        server.port,
        reply_timeout=reply_timeout,
        socket_factory=factory or rc._tcp_connect,
    )
    kwargs.setdefault('default_speed', 0.1)
    kwargs.setdefault('angular_speed', 2.0)
    return bc.RobotBridge(client, LIMITS, reconnect_initial_s=0.05, reconnect_max_s=0.2, **kwargs)


@pytest.fixture
def sim():
    server = start_sim()
    yield server
    server.stop()


def test_phase_values_match_tap_event():
    from tactile_msgs.msg import TapEvent

    assert (bc.STARTED, bc.AT_DEPTH, bc.DONE, bc.FAILED) == (
        TapEvent.STARTED,
        TapEvent.AT_DEPTH,
        TapEvent.DONE,
        TapEvent.FAILED,
    )


@pytest.mark.parametrize(
    'target, speed, reason',
    [
        (Frame([0.30, 0.0, 0.02]), None, 'x = 300.0 mm is outside the workspace'),
        (Frame([0.0, 0.0, 0.001]), None, 'z = 1.0 mm is outside the workspace'),
        (
            Frame([0.0, 0.0, 0.02], [math.cos(0.1), math.sin(0.1), 0, 0]),
            None,
            'tilt 11.46 deg exceeds',
        ),
        (Frame([0.0, 0.0, 0.02], transforms.from_yaw(2.0)), None, 'yaw 114.6 deg is outside'),
        (Frame([0.0, 0.0, 0.02]), 0.5, 'speed 500.0 mm/s exceeds the limit 200.0 mm/s'),
    ],
)
def test_refused_moves_send_zero_bytes(sim, target, speed, reason):
    factory = CountingFactory()
    bridge = make_bridge(sim, factory)
    bridge.connect()
    before, received_before = factory.sent, sim.stats.bytes_received
    with pytest.raises(LimitViolation, match=reason):
        bridge.move_to(target, speed)
    assert factory.sent == before
    assert sim.stats.bytes_received == received_before
    np.testing.assert_allclose(sim.arm.sensor_pose().position, [0, 0, 0.030])
    bridge.close()


def test_refused_tap_sends_zero_bytes(sim):
    factory = CountingFactory()
    bridge = make_bridge(sim, factory)
    bridge.connect()
    before = factory.sent
    phases = []
    outcome = bridge.tap(
        bc.TapGoal(0.0, 0.0, 0.0, 0.008, 0.001),
        FAST,
        lambda p, m: phases.append((p, m)),
        threading.Event(),
    )
    assert not outcome.success and 'tap depth 8.00 mm outside [0, 5.00] mm' in outcome.message
    outcome = bridge.tap(
        bc.TapGoal(0.3, 0.0, 0.0, 0.004, 0.001),
        FAST,
        lambda p, m: phases.append((p, m)),
        threading.Event(),
    )
    assert 'x = 300.0 mm is outside' in outcome.message
    assert [p for p, _ in phases] == [bc.FAILED, bc.FAILED]
    assert factory.sent == before
    bridge.close()


def test_start_outside_workspace_refuses_every_move():
    server = start_sim(start=(0.0, 0.0, 0.25))  # above the bridge's 100 mm ceiling
    try:
        factory = CountingFactory()
        bridge = make_bridge(server, factory)
        bridge.connect()
        before = factory.sent
        with pytest.raises(LimitViolation, match='current pose.*by hand'):
            bridge.move_to(Frame([0, 0, 0.05]))
        assert factory.sent == before
        bridge.close()
    finally:
        server.stop()


def test_move_to_and_tap_sequence(sim):
    bridge = make_bridge(sim)
    bridge.connect()
    assert 'simulated' in bridge.info
    reached = bridge.move_to(Frame([0.05, 0.01, 0.02], transforms.from_yaw(0.5)))
    np.testing.assert_allclose(reached.position, [0.05, 0.01, 0.02], atol=1e-6)
    events = []

    def on_phase(phase, message):
        events.append((phase, sim.arm.sensor_pose().position.copy()))

    outcome = bridge.tap(
        bc.TapGoal(0.05, 0.0, 0.3, 0.004, 0.001), FAST, on_phase, threading.Event()
    )
    assert outcome.success, outcome.message
    assert [p for p, _ in events] == [bc.STARTED, bc.AT_DEPTH, bc.DONE]
    np.testing.assert_allclose(
        events[1][1], [0.05, 0.0, 0.006], atol=1e-6
    )  # 4 mm below the 10 mm crest
    np.testing.assert_allclose(events[2][1], [0.05, 0.0, 0.015], atol=1e-6)  # back at clearance
    assert transforms.yaw_of(sim.arm.sensor_pose().quaternion) == pytest.approx(0.3, abs=1e-5)
    assert sim.arm.visited_min[2] == pytest.approx(0.006, abs=1e-6)  # never deeper than commanded
    bridge.close()


def test_cancel_during_dwell_retracts(sim):
    bridge = make_bridge(sim)
    bridge.connect()
    cancel = threading.Event()
    phases = []

    def on_phase(phase, message):
        phases.append(phase)
        if phase == bc.AT_DEPTH:
            cancel.set()

    settings = bc.TapSettings(
        dwell=30.0, tap_speed=0.1, travel_speed=0.2
    )  # cancel ends the long dwell
    outcome = bridge.tap(bc.TapGoal(0.0, 0.0, 0.0, 0.004, 0.001), settings, on_phase, cancel)
    assert outcome.cancelled and not outcome.success and 'retracted' in outcome.message
    assert phases == [bc.STARTED, bc.AT_DEPTH, bc.FAILED]
    np.testing.assert_allclose(sim.arm.sensor_pose().position, [0, 0, 0.015], atol=1e-6)
    bridge.close()


def test_cancel_before_depth_retracts_from_where_it_got(sim):
    bridge = make_bridge(sim)
    bridge.connect()
    cancel = threading.Event()
    original = bridge._move_locked
    calls = []

    def move_and_cancel_after_approach(frame, speed, what):
        calls.append(what)
        result = original(frame, speed, what)
        if what == 'tap approach pose':
            cancel.set()
        return result

    bridge._move_locked = move_and_cancel_after_approach
    outcome = bridge.tap(bc.TapGoal(0.0, 0.0, 0.0, 0.004, 0.001), FAST, lambda p, m: None, cancel)
    assert outcome.cancelled and 'retracted' in outcome.message
    assert calls == ['tap travel pose', 'tap approach pose', 'tap clear pose']
    assert sim.arm.visited_min[2] == pytest.approx(0.011, abs=1e-6)  # never went to depth
    bridge.close()


def test_drop_mid_tap_fails_without_replay_then_reconnects():
    # commands: 1 info, 2 zone, 3 speed, 4 get pose, 5 speed (travel), 6 travel move, 7 get pose,
    # 8 speed (tap), 9 approach move -> dropped half-way
    server = start_sim(Faults(drop_on_command=9))
    try:
        bridge = make_bridge(server)
        bridge.connect()
        phases = []
        outcome = bridge.tap(
            bc.TapGoal(0.0, 0.0, 0.0, 0.004, 0.001),
            FAST,
            lambda p, m: phases.append((p, m)),
            threading.Event(),
        )
        assert not outcome.success and not outcome.cancelled
        assert 'connection lost during the move to tap approach pose' in outcome.message
        assert 'not retried' in outcome.message
        assert phases[-1][0] == bc.FAILED
        assert bridge.pose is None and not bridge.connected
        assert bridge.outage_s() is not None and bridge.last_outage_s is None
        with pytest.raises(bc.MotionFailed, match='current pose unknown'):
            bridge.move_to(Frame([0, 0, 0.02]))
        received = server.stats.bytes_received
        assert bridge.maybe_reconnect()
        assert bridge.connection_losses == 1 and bridge.connects == 2
        # ~/status says how long the controller was away (disconnected_s, last_outage_s).
        assert bridge.outage_s() is None and bridge.last_outage_s >= 0.0
        # re-read after reconnect: the controller finished the approach move, nothing was replayed
        np.testing.assert_allclose(bridge.pose.position, [0, 0, 0.011], atol=1e-6)
        assert server.arm.visited_min[2] == pytest.approx(0.011, abs=1e-6)
        # after reconnecting only info (2 B), zone (16 B), speed (10 B) and get pose (2 B) were
        # sent
        assert server.stats.bytes_received - received == 2 + 16 + 10 + 2
        bridge.close()
    finally:
        server.stop()


def test_a_connect_that_failed_after_set_speed_sends_the_speed_again():
    # commands: 1 info, 2 zone, 3 speed, 4 get pose -> dropped: the connect fails after the speed
    # went out
    server = start_sim(Faults(drop_on_command=4))
    try:
        bridge = make_bridge(server)
        with pytest.raises(rc.RapidError):
            bridge.connect()
        received = server.stats.bytes_received
        bridge.connect()  # the controller may have restarted meanwhile: its speed is not known
        # info (2 B), zone (16 B), speed (10 B), get pose (2 B)
        assert server.stats.bytes_received - received == 2 + 16 + 10 + 2
        bridge.close()
    finally:
        server.stop()


def test_nack_on_move_keeps_the_connection():
    server = start_sim(Faults(nack_codes=parse_codes('2')))
    try:
        bridge = make_bridge(server)
        bridge.connect()
        with pytest.raises(bc.MotionFailed, match='controller refused the move'):
            bridge.move_to(Frame([0, 0, 0.02]))
        assert bridge.connected and bridge.pose is not None
        bridge.close()
    finally:
        server.stop()


def test_late_move_reply_times_out_and_is_reported_not_retried():
    server = start_sim(Faults(reply_delay_s=0.25))
    try:
        bridge = make_bridge(server, reply_timeout=0.5)
        bridge.connect()  # every reply is 0.25 s late: within the 0.5 s reply timeout
        bridge.client.reply_timeout = 0.1
        moves_before = server.stats.commands
        # 10 mm at 0.1 m/s = 0.1 s; timeout 0.1 * 1.5 + 0.1 s < 0.1 s motion + 0.25 s delay
        with pytest.raises(
            bc.MotionFailed, match='connection lost during the move.*MOVE_LINEAR.*not retried'
        ):
            bridge.move_to(Frame([0, 0, 0.02]))
        assert not bridge.connected and bridge.pose is None
        assert server.stats.commands - moves_before == 1  # the move, once
    finally:
        server.stop()


def test_reconnect_backs_off_while_the_controller_refuses():
    server = start_sim(Faults(refuse_connections=3))
    try:
        clock = [0.0]
        client = rc.RapidClient('127.0.0.1', server.port, reply_timeout=1.0)
        bridge = bc.RobotBridge(
            client,
            LIMITS,
            default_speed=0.1,
            reconnect_initial_s=1.0,
            reconnect_max_s=4.0,
            clock=lambda: clock[0],
        )
        attempts = []
        for t in [0.0, 0.5, 1.0, 2.9, 3.0, 6.9, 7.0, 7.0]:
            clock[0] = t
            before = server.stats.connections
            ok = bridge.maybe_reconnect()
            attempts.append((t, server.stats.connections - before, ok))
        # tried at 0 (fail, wait 1), 1.0 (fail, wait 2), 3.0 (fail, wait 4), 7.0 (success)
        assert [(t, n) for t, n, _ in attempts if n] == [(0.0, 1), (1.0, 1), (3.0, 1), (7.0, 1)]
        assert attempts[-2][2] is True and bridge.connected
        assert 'connect failed' in bridge.last_error
        bridge.close()
    finally:
        server.stop()


def test_limits_validation():
    with pytest.raises(ValueError, match='xmin<xmax'):
        Limits(
            box=(1, 0, 0, 1, 0, 1),
            max_tilt=0.1,
            yaw_min=-1,
            yaw_max=1,
            max_speed=1,
            max_angular_speed=1,
        )
    with pytest.raises(ValueError, match='yaw limits'):
        Limits(
            box=(0, 1, 0, 1, 0, 1),
            max_tilt=0.1,
            yaw_min=1,
            yaw_max=-1,
            max_speed=1,
            max_angular_speed=1,
        )
    with pytest.raises(LimitViolation, match='not unit length'):
        LIMITS.check_pose([0, 0, 0.02], [2, 0, 0, 0])


@pytest.mark.parametrize(
    'faults, expected',
    [
        (Faults(nack_codes=parse_codes('2')), 'controller refused the move to tap travel pose'),
        (Faults(garbage_codes=parse_codes('2')), 'garbage ack'),
        (Faults(short_reply_codes=parse_codes('2')), 'connection closed after 1 of 2 bytes'),
        (Faults(reply_delay_s=1.5), 'no complete reply within the timeout'),
        (Faults(drop_on_command=10), 'connection lost during the move'),
        (Faults(garbage_codes=parse_codes('9')), 'GET_POSE: garbage ack'),
        (Faults(refuse_connections=100), 'connect failed'),
    ],
    ids=['nack', 'garbage', 'short', 'delay', 'drop', 'garbage-pose', 'refused'],
)
def test_every_fault_ends_in_a_clear_error_bounded_and_inside_the_limits(faults, expected):
    import time

    server = start_sim(faults)
    try:
        bridge = make_bridge(server, reply_timeout=0.5)
        start = time.monotonic()
        try:
            bridge.connect()
            outcome = bridge.tap(
                bc.TapGoal(0.02, 0.0, 0.2, 0.004, 0.001),
                FAST,
                lambda p, m: None,
                threading.Event(),
            )
            message = outcome.message
            assert not outcome.success
        except rc.RapidError:
            message = bridge.last_error
        assert expected in message
        assert time.monotonic() - start < 8.0  # bounded by the timeouts
        low, high = server.arm.visited_min, server.arm.visited_max
        box = LIMITS.box
        assert box[0] <= low[0] and high[0] <= box[1] and box[2] <= low[1] and high[1] <= box[3]
        assert box[4] <= low[2] and high[2] <= box[5]
        if not bridge.connected:
            assert bridge.pose is None  # nothing moves until a reconnect has re-read the pose
        bridge.close()
    finally:
        server.stop()

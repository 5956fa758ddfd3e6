"""The client against the simulated controller, including every injected fault."""

import math
import socket
import time

import numpy as np
import pytest
from abb_rapid_bridge.sim_core import Faults, KinematicArm, SimController, parse_codes
from abb_rapid_bridge.transforms import Frame
from isolation import free_port

from abb_rapid_bridge import client as rc
from abb_rapid_bridge import protocol, transforms

WORKSPACE = (-0.3, 0.3, -0.2, 0.2, 0.003, 0.3)
START = Frame([0.0, 0.0, 0.030], transforms.IDENTITY)


def make_sim(faults=None, **arm_kwargs):
    arm_kwargs.setdefault('linear_speed', 0.2)
    arm = KinematicArm(START, WORKSPACE, **arm_kwargs)
    return SimController(arm, port=0, faults=faults).start()


@pytest.fixture
def sim():
    server = make_sim()
    yield server
    server.stop()


def connect(server, **kwargs):
    kwargs.setdefault('reply_timeout', 2.0)
    client = rc.RapidClient('127.0.0.1', server.port, **kwargs)
    client.connect()
    return client


def test_every_command_against_the_sim(sim):
    client = connect(sim)
    assert 'simulated' in client.info()
    client.set_speed(200.0, 90.0)
    client.set_zone(True)
    client.set_zone(False, 1.0, 1.0, 0.1)
    client.set_tcp((0, 0, 0, 1, 0, 0, 0))
    client.set_work_object((0, 0, 0, 1, 0, 0, 0))
    np.testing.assert_allclose(client.get_pose(), (0, 0, 30, 1, 0, 0, 0), atol=1e-5)
    target = protocol.pose_to_wire([0.01, 0.02, 0.02], transforms.from_yaw(0.3))
    client.move_linear(target)
    np.testing.assert_allclose(client.get_pose(), target, atol=1e-4)
    client.move_circular(
        protocol.pose_to_wire([0.02, 0.03, 0.02], transforms.from_yaw(0.3)),
        protocol.pose_to_wire([0.03, 0.02, 0.02], transforms.from_yaw(0.3)),
    )
    np.testing.assert_allclose(client.get_pose()[:3], (30, 20, 20), atol=1e-3)
    client.move_joints((10, 20, 30, 40, 50, 60))
    np.testing.assert_allclose(client.get_joints(), (10, 20, 30, 40, 50, 60))
    client.close()
    assert not client.connected
    assert sim.stats.nacks == 0


def test_work_object_and_tool_change_the_wire_pose_not_the_sensor(sim):
    client = connect(sim)
    client.set_work_object((100.0, 0, 0, 1, 0, 0, 0))
    np.testing.assert_allclose(client.get_pose()[:3], (-100.0, 0, 30), atol=1e-4)
    client.set_tcp((0, 0, 10.0, 1, 0, 0, 0))
    np.testing.assert_allclose(client.get_pose()[:3], (-100.0, 0, 40), atol=1e-4)
    np.testing.assert_allclose(sim.arm.sensor_pose().position, [0, 0, 0.030], atol=1e-9)
    client.close()


def test_motion_takes_the_time_the_speed_implies_and_interpolates():
    with make_sim(linear_speed=0.05) as server:
        client = connect(server)
        client.set_speed(50.0, 90.0)
        start = time.monotonic()
        client.move_linear(protocol.pose_to_wire([0.0, 0.0, 0.010], transforms.IDENTITY))
        elapsed = time.monotonic() - start
        assert elapsed >= 0.020 / 0.05 * 0.95  # 20 mm at 50 mm/s
        # mid-way pose is on the straight line between start and end
        arm = server.arm
        duration = arm.move_linear(protocol.pose_to_wire([0.0, 0.0, 0.030], transforms.IDENTITY))
        mid = arm.sensor_pose(arm._motion.start + duration / 2).position
        np.testing.assert_allclose(mid, [0, 0, 0.020], atol=1e-6)
        arm.finish()
        client.close()


def test_pose_outside_the_sim_workspace_is_nacked_without_motion(sim):
    client = connect(sim)
    with pytest.raises(rc.Nack):
        client.move_linear(protocol.pose_to_wire([0.0, 0.0, 0.001], transforms.IDENTITY))
    assert client.connected  # a NACK keeps the stream in step
    np.testing.assert_allclose(client.get_pose()[:3], (0, 0, 30), atol=1e-4)
    assert sim.arm.visited_min[2] >= WORKSPACE[4]
    with pytest.raises(rc.Nack):
        client.move_joints((0, 0, 0, 0, 130, 0))  # joint 5 beyond +-120
    with pytest.raises(rc.Nack):
        client.set_speed(-1.0, 10.0)
    client.close()


def test_unknown_code_is_nacked(sim):
    with socket.create_connection(('127.0.0.1', sim.port), timeout=2) as s:
        s.sendall(b'\x00\x2a')
        assert s.recv(16) == b'\x00\x00'


def test_info_without_terminator_from_a_labs_style_server():
    """The labs' server sends ack + text with no newline: the quiet gap ends the read."""
    listener = socket.socket()
    listener.bind(('127.0.0.1', 0))
    listener.listen(1)
    client = rc.RapidClient('127.0.0.1', listener.getsockname()[1], info_idle_s=0.05)
    client.connect()
    conn, _ = listener.accept()
    try:
        import threading

        def serve():
            assert conn.recv(2) == b'\x00\x00'
            conn.sendall(b'\x00\x01' + b'120-501234, 6.10, IRB 120, 192.168.125.1')

        t = threading.Thread(target=serve)
        t.start()
        assert client.info() == '120-501234, 6.10, IRB 120, 192.168.125.1'
        t.join()
    finally:
        client.close(send_close=False)
        conn.close()
        listener.close()


def test_client_counts_bytes(sim):
    client = connect(sim)
    client.get_pose()
    assert client.bytes_sent == 2 and client.bytes_received == 30
    client.close()


# ---- injected faults: each ends in a clear error, bounded by the timeouts ----


def test_nack_fault():
    with make_sim(Faults(nack_codes=parse_codes('9'))) as server:
        client = connect(server)
        with pytest.raises(rc.Nack, match='GET_POSE'):
            client.get_pose()
        assert client.connected
        client.get_joints()
        client.close()


def test_garbage_fault_closes_the_connection():
    with make_sim(Faults(garbage_codes=parse_codes('9'))) as server:
        client = connect(server)
        with pytest.raises(rc.GarbageReply, match='garbage ack'):
            client.get_pose()
        assert not client.connected
        with pytest.raises(rc.ConnectionClosed, match='not connected'):
            client.get_pose()


def test_short_reply_fault():
    with make_sim(Faults(short_reply_codes=parse_codes('9'))) as server:
        client = connect(server)
        with pytest.raises(rc.ShortReply, match='closed after 13 of 28 bytes'):
            client.get_pose()
        assert not client.connected


def test_delayed_reply_times_out_then_reconnects_cleanly():
    with make_sim(Faults(reply_delay_s=0.6)) as server:
        client = connect(server, reply_timeout=0.2)
        with pytest.raises(
            rc.Timeout, match='GET_POSE'
        ):  # the client's 0.2 s deadline, not the 0.6 s reply
            client.get_pose()
        assert not client.connected  # the late reply can never be read as the next one
        client.reply_timeout = 3.0
        client.connect()
        np.testing.assert_allclose(client.get_pose()[:3], (0, 0, 30), atol=1e-4)
        client.close()


def test_refused_connections_then_accepted():
    with make_sim(Faults(refuse_connections=2)) as server:
        client = rc.RapidClient('127.0.0.1', server.port, reply_timeout=1.0)
        failures = 0
        for _ in range(3):
            try:
                client.connect()
                client.info()
                break
            except rc.RapidError:
                failures += 1
        assert failures == 2
        assert server.stats.refused == 2
        client.close()


def test_connect_to_nothing_fails_clearly():
    client = rc.RapidClient('127.0.0.1', free_port(), connect_timeout=0.5)
    with pytest.raises(rc.ConnectFailed, match='failed'):
        client.connect()


def test_drop_mid_motion_finishes_the_move_and_serves_the_next_client():
    # command 1 = set speed, 2 = the move that is dropped half-way
    with make_sim(Faults(drop_on_command=2), linear_speed=0.1) as server:
        client = connect(server)
        client.set_speed(100.0, 90.0)
        target = protocol.pose_to_wire([0.0, 0.0, 0.010], transforms.IDENTITY)
        with pytest.raises(rc.ConnectionClosed):
            client.move_linear(target, timeout=2.0)
        assert not client.connected
        client.connect()
        # the controller completed the move it had started (as RAPID does), nothing replayed
        np.testing.assert_allclose(client.get_pose()[:3], (0, 0, 10), atol=1e-4)
        assert server.stats.commands == 3
        client.close()


def test_sim_refuses_non_loopback_host():
    arm = KinematicArm(START, WORKSPACE)
    with pytest.raises(ValueError, match='loopback'):
        SimController(arm, port=0, host='0.0.0.0')


def test_parse_codes():
    assert parse_codes(' 2, 9,') == {2, 9}
    with pytest.raises(ValueError, match='not a command code'):
        parse_codes('2, 42')


def test_move_circular_collinear_is_refused(sim):
    client = connect(sim)
    with pytest.raises(rc.Nack):
        client.move_circular(
            protocol.pose_to_wire([0, 0, 0.02], transforms.IDENTITY),
            protocol.pose_to_wire([0, 0, 0.01], transforms.IDENTITY),
        )
    client.close()


def test_transforms_round_trip():
    q = transforms.from_yaw(0.7)
    assert transforms.yaw_of(q) == pytest.approx(0.7)
    assert transforms.tilt_of(q) == pytest.approx(0.0, abs=1e-7)
    tilted = transforms.multiply(q, [math.cos(0.05), math.sin(0.05), 0, 0])
    assert transforms.tilt_of(tilted) == pytest.approx(0.1)
    f = Frame([1, 2, 3], tilted)
    np.testing.assert_allclose((f * f.inverse()).position, 0, atol=1e-12)

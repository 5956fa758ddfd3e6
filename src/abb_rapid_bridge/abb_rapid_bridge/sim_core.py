"""Simulated IRB 120 controller: the RAPID protocol server and a kinematic arm, ROS-free.

It stands in for the RAPID server module (rapid/TacTipServer.mod) and behaves
like it where the bridge can tell: one client at a time, requests framed by
their command code, replies only when a move has reached its fine point,
motion time from the set speed, software workspace limits (NACK, no motion),
IRB 120 joint limits, and a dropped client does not stop a running move (the
controller finishes it, then returns to listening).

Time: a move takes distance / speed on the controller's clock, the wall clock
(``sim_clock.WallClock``) or simulated time (``sim_clock.SimClock``, stepped by the
node's ``ClockDriver``); its reply goes out when that clock reaches the move's end.
Fault delays (``reply_delay_s``) stay on the wall clock: they stand for a slow TCP peer.

Frames: the arm holds the flange pose in the world frame (the stimulus plate's
'work' frame of the shared contract). The wire pose is the current TCP in the
current work object: ``wobj^-1 * flange * tcp``. The published sensor pose is
``flange * sensor_tool`` (the apex of the tip). With the defaults (identity
tool, work object and sensor tool) all three coincide.

Not modelled: arm kinematics (joints are bookkeeping; MoveAbsJ does not move
the TCP), zones other than fine, acceleration, singularities, reach.
"""

from __future__ import annotations

import math
import random
import socket
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from . import protocol, transforms
from .protocol import Command
from .sim_clock import WallClock
from .transforms import Frame

#: IRB 120 joint limits, degrees (product specification).
IRB120_JOINT_LIMITS_DEG = (
    (-165, 165),
    (-110, 110),
    (-110, 70),
    (-160, 160),
    (-120, 120),
    (-400, 400),
)


def parse_codes(text: str) -> frozenset:
    """'2, 9' -> frozenset({2, 9}); ValueError naming the bad entry."""
    codes = set()
    for item in (t.strip() for t in str(text).split(',')):
        if not item:
            continue
        try:
            codes.add(int(Command(int(item))))
        except ValueError:
            raise ValueError(
                f'{item!r} is not a command code of the protocol '
                f'({", ".join(str(int(c)) for c in Command)})'
            ) from None
    return frozenset(codes)


@dataclass
class Faults:
    """What the simulated controller does wrong, on purpose (all off by default)."""

    refuse_connections: int = 0  # reset the first N connections at once
    drop_on_command: int = 0  # drop the connection during the N-th command (moves: half-way)
    reply_delay_s: float = 0.0  # wait this long before every reply
    nack_codes: frozenset = field(default_factory=frozenset)  # answer these codes with ack 0
    garbage_codes: frozenset = field(
        default_factory=frozenset
    )  # answer with an invalid ack and junk
    short_reply_codes: frozenset = field(
        default_factory=frozenset
    )  # send half the reply, then close

    def __post_init__(self):
        if self.refuse_connections < 0 or self.drop_on_command < 0:
            raise ValueError('refuse_connections and drop_on_command must be >= 0')
        if not (math.isfinite(self.reply_delay_s) and self.reply_delay_s >= 0):
            raise ValueError(f'reply_delay_s must be >= 0, got {self.reply_delay_s}')


class _Motion:
    """A timed path: pose_fn(s) for s in [0, 1] over ``duration`` seconds from ``start``."""

    def __init__(self, start: float, duration: float, pose_fn, end: Frame):
        self.start, self.duration, self.pose_fn, self.end = start, duration, pose_fn, end

    def at(self, now: float) -> Frame:
        if self.duration <= 0 or now >= self.start + self.duration:
            return self.end
        return self.pose_fn(max(0.0, (now - self.start) / self.duration))


def _circle_through(a, b, c):
    """Centre, radius, start angle, signed sweep and basis of the circle a -> b -> c."""
    ab, ac = b - a, c - a
    normal = np.cross(ab, ac)
    n2 = float(np.dot(normal, normal))
    if n2 < 1e-18:
        raise ValueError('MoveC points are collinear')
    centre = a + (
        np.dot(ac, ac) * np.cross(normal, ab) + np.dot(ab, ab) * np.cross(ac, normal)
    ) / (2 * n2)
    u = (a - centre) / np.linalg.norm(a - centre)
    w = normal / math.sqrt(n2)
    v = np.cross(w, u)

    def angle(p):
        d = p - centre
        return math.atan2(float(np.dot(d, v)), float(np.dot(d, u))) % (2 * math.pi)

    return centre, float(np.linalg.norm(a - centre)), u, v, angle(b), angle(c)


class KinematicArm:
    """Pose, speed and limits of the simulated arm; time-based, thread-safe. SI units inside."""

    def __init__(
        self,
        initial_sensor_pose: Frame,
        workspace,
        sensor_tool: Frame | None = None,
        linear_speed: float = 0.020,
        angular_speed: float = math.radians(30.0),
        clock=time.monotonic,
    ):
        self._clock = clock
        self._lock = threading.Lock()
        self.workspace = np.asarray(workspace, dtype=float).reshape(6)
        if np.any(self.workspace[0::2] >= self.workspace[1::2]):
            raise ValueError(
                f'workspace needs xmin<xmax, ymin<ymax, zmin<zmax, got {self.workspace.tolist()}'
            )
        self.sensor_tool = sensor_tool or Frame()
        self.tcp = Frame()
        self.wobj = Frame()
        self.linear_speed = linear_speed
        self.angular_speed = angular_speed
        self.fine = True
        self.joints_deg = np.array([0.0, 0.0, 0.0, 0.0, 90.0, 0.0])
        self._flange = initial_sensor_pose * self.sensor_tool.inverse()
        self._motion: _Motion | None = None
        if not self.inside(initial_sensor_pose.position):
            raise ValueError(
                f'initial pose {initial_sensor_pose.position.tolist()} is outside the workspace'
            )
        self.visited_min = initial_sensor_pose.position.copy()
        self.visited_max = initial_sensor_pose.position.copy()

    def inside(self, p) -> bool:
        x, y, z = p
        b = self.workspace
        return b[0] <= x <= b[1] and b[2] <= y <= b[3] and b[4] <= z <= b[5]

    # ---- reading ----

    def flange(self, now: float | None = None) -> Frame:
        with self._lock:
            return self._flange_at(self._clock() if now is None else now)

    def _flange_at(self, now: float) -> Frame:
        return self._motion.at(now) if self._motion is not None else self._flange

    def sensor_pose(self, now: float | None = None) -> Frame:
        return self.flange(now) * self.sensor_tool

    def wire_pose(self) -> tuple:
        """Current TCP in the work object, wire units."""
        with self._lock:
            frame = self.wobj.inverse() * self._flange_at(self._clock()) * self.tcp
        return protocol.pose_to_wire(frame.position, frame.quaternion)

    def motion_end(self) -> float | None:
        """The time the current move ends (on the arm's clock), or None when it is still."""
        with self._lock:
            m = self._motion
            return None if m is None else m.start + m.duration

    def moving(self, now: float | None = None) -> bool:
        with self._lock:
            m = self._motion
            return m is not None and (self._clock() if now is None else now) < m.start + m.duration

    # ---- commands (called by the server thread; return the motion duration) ----

    def _tcp_world(self, wire_pose) -> Frame:
        position, quaternion = protocol.pose_from_wire(wire_pose)
        return self.wobj * Frame(position, quaternion)

    def _begin(self, path, duration: float) -> float:
        """Check the sensor's path against the workspace (sampled), then start it."""
        samples = [path(s) for s in np.linspace(0.0, 1.0, 41)]
        sensor = [
            (tcp_world * self.tcp.inverse() * self.sensor_tool).position for tcp_world in samples
        ]
        for p in sensor:
            if not self.inside(p):
                raise ValueError(f'path leaves the workspace at {np.round(p, 4).tolist()} m')
        tcp_inverse = self.tcp.inverse()
        end = samples[-1] * tcp_inverse
        with self._lock:
            self._motion = _Motion(self._clock(), duration, lambda s: path(s) * tcp_inverse, end)
            self._flange = end
            self.visited_min = np.minimum(self.visited_min, np.min(sensor, axis=0))
            self.visited_max = np.maximum(self.visited_max, np.max(sensor, axis=0))
        return duration

    def _duration(self, distance: float, rotation: float) -> float:
        return max(distance / self.linear_speed, rotation / self.angular_speed)

    def move_linear(self, wire_pose) -> float:
        start = self.flange() * self.tcp
        target = self._tcp_world(wire_pose)

        def path(s):
            return Frame(
                start.position + s * (target.position - start.position),
                transforms.slerp(start.quaternion, target.quaternion, s),
            )

        distance = float(np.linalg.norm(target.position - start.position))
        rotation = transforms.angle_between(start.quaternion, target.quaternion)
        return self._begin(path, self._duration(distance, rotation))

    def move_circular(self, wire_via, wire_end) -> float:
        start = self.flange() * self.tcp
        via, end = self._tcp_world(wire_via), self._tcp_world(wire_end)
        centre, radius, u, v, via_angle, end_angle = _circle_through(
            start.position, via.position, end.position
        )
        sweep = end_angle if via_angle < end_angle else end_angle - 2 * math.pi

        def path(s):
            a = s * sweep
            return Frame(
                centre + radius * (math.cos(a) * u + math.sin(a) * v),
                transforms.slerp(start.quaternion, end.quaternion, s),
            )

        rotation = transforms.angle_between(start.quaternion, end.quaternion)
        return self._begin(path, self._duration(abs(sweep) * radius, rotation))

    def move_joints(self, joints_deg) -> float:
        joints = np.asarray(joints_deg, dtype=float)
        for i, (j, (lo, hi)) in enumerate(zip(joints, IRB120_JOINT_LIMITS_DEG, strict=True)):
            if not lo <= j <= hi:
                raise ValueError(
                    f'joint {i + 1} = {j:.1f} deg outside the IRB 120 range [{lo}, {hi}]'
                )
        duration = float(np.max(np.abs(joints - self.joints_deg))) / math.degrees(
            self.angular_speed
        )
        self.joints_deg = joints
        return duration

    def finish(self) -> None:
        """The move reached its fine point."""
        with self._lock:
            self._motion = None

    def set_speed(self, linear_mm_s: float, angular_deg_s: float) -> None:
        linear, angular = protocol.speed_from_wire(linear_mm_s, angular_deg_s)
        if not (0 < linear <= 7.0 and 0 < angular <= math.radians(1000.0)):
            raise ValueError(f'speed {linear_mm_s} mm/s, {angular_deg_s} deg/s out of range')
        self.linear_speed, self.angular_speed = linear, angular

    def set_zone(self, fine_flag, pzone_tcp, pzone_ori, zone_ori) -> None:
        if min(pzone_tcp, pzone_ori, zone_ori) < 0:
            raise ValueError('zone sizes must be >= 0')
        self.fine = int(fine_flag) == 1

    def set_frame(self, which: str, wire_pose) -> None:
        position, quaternion = protocol.pose_from_wire(wire_pose)
        if abs(float(np.linalg.norm(quaternion)) - 1.0) > 0.01:
            raise ValueError(f'{which} quaternion is not unit length: {quaternion.tolist()}')
        with self._lock:
            setattr(self, which, Frame(position, quaternion))


@dataclass
class ServerStats:
    connections: int = 0
    refused: int = 0
    commands: int = 0
    nacks: int = 0
    faults_injected: int = 0
    bytes_received: int = 0
    bytes_sent: int = 0
    last_error: str = ''


class _Dropped(Exception):
    """The client went away (or a fault dropped it)."""


class SimController:
    """TCP server on loopback speaking the RAPID protocol for a KinematicArm."""

    def __init__(
        self,
        arm: KinematicArm,
        port: int = 5000,
        host: str = '127.0.0.1',
        faults: Faults | None = None,
        info_text: str = 'ABB IRB 120 simulated controller, abb_rapid_bridge',
        seed: int = 0,
        poll_s: float = 0.1,
        on_motion_end=None,
        clock=None,
    ):
        if host not in ('127.0.0.1', 'localhost'):
            raise ValueError(
                f'the simulated controller listens on loopback only (127.0.0.1), not {host!r}'
            )
        self.arm = arm
        # the arm's clock with a wait: WallClock, or the SimClock the arm was built on
        self.clock = clock or WallClock()
        self.faults = faults or Faults()
        self.info_text = info_text
        self._on_motion_end = on_motion_end  # called (server thread) when a move reaches its end
        self.stats = ServerStats()
        self._random = random.Random(seed)
        self._poll_s = poll_s
        self._stop = threading.Event()
        self._listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._listener.bind(('127.0.0.1', int(port)))
        except OSError as error:
            self._listener.close()
            raise ValueError(f'cannot listen on 127.0.0.1:{port}: {error}') from None
        self._listener.listen(1)
        self._listener.settimeout(poll_s)
        self.port = self._listener.getsockname()[1]
        self._thread = threading.Thread(
            target=self._serve_forever, name='sim-controller', daemon=True
        )

    def start(self) -> SimController:
        """Serve in a background thread (idempotent)."""
        if not self._thread.is_alive():
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self._listener.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    # ---- connection loop ----

    def _serve_forever(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                break
            self.stats.connections += 1
            if self.stats.connections <= self.faults.refuse_connections:
                self.stats.refused += 1
                self.stats.faults_injected += 1
                # linger 0: the close sends RST, as a controller that is not serving would
                conn.setsockopt(
                    socket.SOL_SOCKET, socket.SO_LINGER, b'\x01\x00\x00\x00\x00\x00\x00\x00'
                )
                conn.close()
                continue
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            try:
                self._serve_client(conn)
            except _Dropped:
                pass
            except OSError as error:
                self.stats.last_error = f'socket error: {error}'
            finally:
                conn.close()

    def _recv_exact(self, conn, size: int) -> bytes:
        data = bytearray()
        conn.settimeout(self._poll_s)
        while len(data) < size:
            if self._stop.is_set():
                raise _Dropped()
            try:
                chunk = conn.recv(size - len(data))
            except TimeoutError:
                continue
            if not chunk:
                raise _Dropped()
            data += chunk
        self.stats.bytes_received += len(data)
        return bytes(data)

    def _send(self, conn, data: bytes) -> None:
        conn.sendall(data)
        self.stats.bytes_sent += len(data)

    def _serve_client(self, conn) -> None:
        while not self._stop.is_set():
            raw = self._recv_exact(conn, protocol.ACK_SIZE)
            code = protocol.decode_code(raw)
            self.stats.commands += 1
            try:
                body = self._recv_exact(conn, protocol.request_body_size(code))
            except protocol.ProtocolError as error:
                self.stats.last_error = str(error)
                self.stats.nacks += 1
                self._send(conn, protocol.NACK_FRAME)
                continue
            code, values = protocol.decode_request(raw + body)
            if code == Command.CLOSE:
                raise _Dropped()
            drop = self.stats.commands == self.faults.drop_on_command
            reply = self._execute(conn, code, values, drop)
            self._reply(conn, code, reply)

    def _execute(self, conn, code: Command, values, drop: bool) -> bytes:
        """Run one command; return its reply frame."""
        if code in self.faults.nack_codes:
            self.stats.faults_injected += 1
            self.stats.nacks += 1
            return protocol.encode_reply(code, ok=False)
        try:
            duration = self._apply(code, values)
        except ValueError as error:
            self.stats.last_error = f'{code.name} refused: {error}'
            self.stats.nacks += 1
            if drop:
                self._drop_now(conn)
            return protocol.encode_reply(code, ok=False)
        if duration is not None:
            end = self.arm.motion_end()
            end = self.clock.now() + duration if end is None else end  # MoveAbsJ: no path
            if drop:  # half-way through the move
                self.clock.wait_until(end - duration / 2.0, self._stop)
                self._drop_now(conn, finish_motion_at=end)
            self.clock.wait_until(end, self._stop)
            self._finish_motion()
        elif drop:
            self._drop_now(conn)
        if code == Command.INFO:
            return protocol.encode_reply(code, text=self.info_text)
        if code == Command.GET_POSE:
            return protocol.encode_reply(code, values=self.arm.wire_pose())
        if code == Command.GET_JOINTS:
            return protocol.encode_reply(code, values=tuple(self.arm.joints_deg))
        return protocol.encode_reply(code)

    def _apply(self, code: Command, v) -> float | None:
        """Change the arm; a motion's duration, or None. ValueError -> NACK."""
        arm = self.arm
        if code == Command.MOVE_LINEAR:
            return arm.move_linear(v)
        if code == Command.MOVE_CIRCULAR:
            return arm.move_circular(v[:7], v[7:])
        if code == Command.MOVE_JOINTS:
            return arm.move_joints(v)
        if code == Command.SET_TCP:
            arm.set_frame('tcp', v)
        elif code == Command.SET_WORK_OBJECT:
            arm.set_frame('wobj', v)
        elif code == Command.SET_SPEED:
            arm.set_speed(*v)
        elif code == Command.SET_ZONE:
            arm.set_zone(*v)
        return None

    def _drop_now(self, conn, finish_motion_at: float | None = None) -> None:
        """Fault: close the client's connection; a running move still completes first."""
        self.stats.faults_injected += 1
        conn.shutdown(socket.SHUT_RDWR)
        conn.close()
        if finish_motion_at is not None:
            self.clock.wait_until(finish_motion_at, self._stop)
            self._finish_motion()
        raise _Dropped()

    def _finish_motion(self) -> None:
        self.arm.finish()
        if self._on_motion_end is not None:
            self._on_motion_end()

    def _reply(self, conn, code: Command, reply: bytes) -> None:
        if self.faults.reply_delay_s > 0:
            self._stop.wait(self.faults.reply_delay_s)
        if code in self.faults.garbage_codes:
            self.stats.faults_injected += 1
            junk = bytes(self._random.randrange(256) for _ in range(max(len(reply) - 2, 4)))
            self._send(conn, b'\xbe\xef' + junk)
            return
        if code in self.faults.short_reply_codes:
            self.stats.faults_injected += 1
            self._send(conn, reply[: max(1, len(reply) // 2)])
            raise _Dropped()
        self._send(conn, reply)

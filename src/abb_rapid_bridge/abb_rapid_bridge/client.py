"""Blocking client of the RAPID socket protocol, ROS-free, in wire units (mm, deg).

Unlike the labs' established client (one recv after a fixed sleep), every reply
is read to exactly its expected length in a recv loop bounded by a deadline,
so a slow controller costs no more than its own latency and a broken one ends
in a clear exception instead of a hang or a misread:

- ``Nack``: the controller answered ack 0 (refused or failed); the stream is
  still in step and the connection stays usable.
- ``Timeout``: no complete reply before the deadline.
- ``ConnectionClosed``: the peer closed (``ShortReply`` when it closed in the
  middle of a reply).
- ``GarbageReply``: bytes that are not a valid reply.
- ``ConnectFailed``: refused, unreachable or connect timeout.

After any of these except ``Nack`` the client closes its socket: the stream
position is unknown, and a late reply must never be taken for the next one.
Callers reconnect explicitly; nothing is retried here.
"""

from __future__ import annotations

import socket
import threading
import time

from . import protocol
from .protocol import Command


class RapidError(Exception):
    """Base of every client error."""


class Nack(RapidError):
    """The controller replied ack 0 to a command."""


class Timeout(RapidError):
    """No complete reply within the deadline."""


class ConnectionClosed(RapidError):
    """The connection is closed (by the peer, or after an earlier error)."""


class ShortReply(ConnectionClosed):
    """The peer closed the connection in the middle of a reply."""


class GarbageReply(RapidError):
    """Bytes that are not a valid reply of this protocol."""


class ConnectFailed(RapidError):
    """The TCP connection could not be established."""


def _tcp_connect(host: str, port: int, timeout: float) -> socket.socket:
    sock = socket.create_connection((host, port), timeout=timeout)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return sock


class RapidClient:
    """One connection to a RAPID server (real IRC5, virtual controller or the sim).

    Thread-safe: one command at a time (an internal lock), as the server is
    single-threaded. ``socket_factory(host, port, timeout)`` returns a
    connected socket; tests pass one that counts bytes.
    """

    def __init__(
        self,
        host: str,
        port: int,
        connect_timeout: float = 2.0,
        reply_timeout: float = 2.0,
        info_idle_s: float = 0.2,
        socket_factory=_tcp_connect,
        clock=time.monotonic,
    ):
        if connect_timeout <= 0 or reply_timeout <= 0 or info_idle_s <= 0:
            raise ValueError('connect_timeout, reply_timeout and info_idle_s must be > 0')
        self.host, self.port = host, int(port)
        self.connect_timeout = float(connect_timeout)
        self.reply_timeout = float(reply_timeout)
        self.info_idle_s = float(info_idle_s)
        self._socket_factory = socket_factory
        self._clock = clock
        self._sock = None
        self._lock = threading.Lock()
        self.bytes_sent = 0
        self.bytes_received = 0
        self.commands = 0

    # ---- connection ----

    @property
    def connected(self) -> bool:
        return self._sock is not None

    def connect(self) -> None:
        """Open the TCP connection (closing any previous one)."""
        with self._lock:
            self._drop()
            try:
                self._sock = self._socket_factory(self.host, self.port, self.connect_timeout)
            except TimeoutError:
                raise ConnectFailed(
                    f'connect to {self.host}:{self.port} timed out after '
                    f'{self.connect_timeout:g} s'
                ) from None
            except OSError as error:
                raise ConnectFailed(
                    f'connect to {self.host}:{self.port} failed: {error}'
                ) from None

    def close(self, send_close: bool = True) -> None:
        """Say goodbye (code 99, no reply) when possible, then close the socket."""
        with self._lock:
            if self._sock is not None and send_close:
                try:
                    self._sock.settimeout(self.reply_timeout)
                    self._send(protocol.encode_request(Command.CLOSE))
                except OSError:
                    pass
            self._drop()

    def _drop(self) -> None:
        if self._sock is not None:
            try:
                self._sock.close()
            except OSError:
                pass
            self._sock = None

    # ---- commands (wire units) ----

    def info(self) -> str:
        """The controller's identification text."""
        return self._transact(Command.INFO, (), None)

    def move_joints(self, joints_deg, timeout: float | None = None) -> None:
        self._transact(Command.MOVE_JOINTS, joints_deg, timeout)

    def move_linear(self, pose, timeout: float | None = None) -> None:
        """Linear move to pose (x, y, z mm, qw, qx, qy, qz); returns at the fine point."""
        self._transact(Command.MOVE_LINEAR, pose, timeout)

    def move_circular(self, via_pose, end_pose, timeout: float | None = None) -> None:
        self._transact(Command.MOVE_CIRCULAR, (*via_pose, *end_pose), timeout)

    def set_tcp(self, pose) -> None:
        self._transact(Command.SET_TCP, pose, None)

    def set_work_object(self, pose) -> None:
        self._transact(Command.SET_WORK_OBJECT, pose, None)

    def set_speed(self, linear_mm_s: float, angular_deg_s: float) -> None:
        self._transact(Command.SET_SPEED, (linear_mm_s, angular_deg_s), None)

    def set_zone(
        self, fine: bool, pzone_tcp: float = 0.0, pzone_ori: float = 0.0, zone_ori: float = 0.0
    ) -> None:
        self._transact(Command.SET_ZONE, (1 if fine else 0, pzone_tcp, pzone_ori, zone_ori), None)

    def get_joints(self) -> tuple:
        return self._transact(Command.GET_JOINTS, (), None)

    def get_pose(self) -> tuple:
        """TCP pose (x, y, z mm, qw, qx, qy, qz) in the current work object."""
        return self._transact(Command.GET_POSE, (), None)

    # ---- framing ----

    def _transact(self, code: Command, values, timeout):
        frame = protocol.encode_request(code, values)  # bad values raise before any byte is sent
        timeout = self.reply_timeout if timeout is None else float(timeout)
        with self._lock:
            if self._sock is None:
                raise ConnectionClosed(f'not connected to {self.host}:{self.port}')
            try:
                deadline = self._clock() + timeout
                self._sock.settimeout(max(timeout, 1e-3))
                self._send(frame)
                self.commands += 1
                ok = protocol.decode_ack(self._recv_exact(protocol.ACK_SIZE, deadline, code))
                if not ok:
                    raise Nack(f'controller refused {code.name} (ack 0)')
                if code == Command.INFO:
                    return protocol.decode_info(self._recv_text(deadline))
                payload = self._recv_exact(protocol.reply_payload_size(code), deadline, code)
                values = protocol.decode_payload(code, payload)
                return values if values else None
            except Nack:
                raise
            except protocol.ProtocolError as error:
                self._drop()
                raise GarbageReply(f'{code.name}: {error}') from None
            except RapidError:
                self._drop()
                raise
            except OSError as error:
                self._drop()
                raise ConnectionClosed(f'{code.name}: connection error: {error}') from None

    def _send(self, frame: bytes) -> None:
        self._sock.sendall(frame)
        self.bytes_sent += len(frame)

    def _recv_exact(self, size: int, deadline: float, code: Command) -> bytes:
        data = bytearray()
        while len(data) < size:
            remaining = deadline - self._clock()
            if remaining <= 0:
                raise Timeout(
                    f'{code.name}: reply incomplete after the deadline '
                    f'({len(data)} of {size} bytes)'
                )
            self._sock.settimeout(remaining)
            try:
                chunk = self._sock.recv(size - len(data))
            except TimeoutError:
                raise Timeout(
                    f'{code.name}: no complete reply within the timeout '
                    f'({len(data)} of {size} bytes)'
                ) from None
            if not chunk:
                if data:
                    raise ShortReply(
                        f'{code.name}: connection closed after {len(data)} of {size} bytes'
                    )
                raise ConnectionClosed(f'{code.name}: connection closed by the controller')
            data += chunk
            self.bytes_received += len(chunk)
        return bytes(data)

    def _recv_text(self, deadline: float) -> bytes:
        """Info text: up to the newline our servers send, else until the sender goes quiet.

        The labs' server sends the text without a terminator in one send; the
        quiet gap (``info_idle_s``) after the first bytes ends it there.
        """
        data = bytearray()
        while not data.endswith(protocol.INFO_TERMINATOR) and len(data) < protocol.MAX_INFO_BYTES:
            remaining = deadline - self._clock()
            wait = remaining if not data else min(remaining, self.info_idle_s)
            if wait <= 0:
                if data:
                    break
                raise Timeout('INFO: no text within the timeout')
            self._sock.settimeout(wait)
            try:
                chunk = self._sock.recv(protocol.MAX_INFO_BYTES - len(data))
            except TimeoutError:
                if data:
                    break
                raise Timeout('INFO: no text within the timeout') from None
            if not chunk:
                if data:
                    break
                raise ShortReply('INFO: connection closed after the ack')
            data += chunk
            self.bytes_received += len(chunk)
        return bytes(data)

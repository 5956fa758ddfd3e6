"""A Foxglove WebSocket protocol client: the ``view_probe`` tool and the tests' viewer.

The client speaks the protocol as the Foxglove app does: it offers the subprotocols
``foxglove.websocket.v1`` and ``foxglove.sdk.v1`` (foxglove-sdk 0.30 serves only the
latter), reads ``serverInfo`` and ``advertise``, sends ``subscribe`` and decodes binary
message data (opcode 1: subscription id uint32, log time uint64, payload; little-endian).
Protobuf payloads are decoded with the schema the server advertised, so a test checks the
schema as well as the content.

``ros2 run tactile_tools view_probe [URL] [--seconds S]`` checks a live view without a browser:
it subscribes to every channel and prints each one's schema, message rate and bandwidth.
"""

from __future__ import annotations

import argparse
import base64
import json
import struct
import sys
import time

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.json_format import MessageToDict
from websockets.sync.client import connect

SUBPROTOCOLS = ['foxglove.websocket.v1', 'foxglove.sdk.v1']
MESSAGE_DATA = 1


def protobuf_class(schema_name: str, schema: bytes):
    """Message class of ``schema_name`` from a serialized FileDescriptorSet."""
    files = descriptor_pb2.FileDescriptorSet.FromString(schema)
    pool = descriptor_pool.DescriptorPool()
    for file in files.file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


def decode(channel: dict, payload: bytes):
    """A message payload as a dict, by the advertised channel's encoding and schema."""
    if channel['encoding'] == 'json':
        return json.loads(payload)
    if channel['encoding'] == 'protobuf':
        cls = protobuf_class(channel['schemaName'], base64.b64decode(channel['schema']))
        return MessageToDict(cls.FromString(payload), preserving_proto_field_name=True)
    raise ValueError(f'cannot decode encoding {channel["encoding"]!r}')


class FoxgloveClient:
    """One viewer connection: channels by topic, and the decoded messages received."""

    def __init__(self, url: str, timeout: float = 10.0, keep: bool = True):
        """Connect, retrying a refused connection (a server still starting) for ``timeout`` s.

        ``keep=False`` counts messages and bytes per topic without decoding them.
        """
        deadline = time.monotonic() + timeout
        while True:
            try:
                self.ws = connect(
                    url, subprotocols=SUBPROTOCOLS, open_timeout=timeout, max_size=64 * 2**20
                )
                break
            except ConnectionRefusedError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        self.subprotocol = self.ws.subprotocol
        self.keep = keep
        self.server_info = None
        self.channels: dict[str, dict] = {}
        self._by_subscription: dict[int, dict] = {}
        self.messages: dict[str, list] = {}
        self.counts: dict[str, int] = {}
        self.bytes: dict[str, int] = {}

    def wait_for_channels(self, topics, timeout: float = 10.0) -> None:
        """Read control messages until every topic in ``topics`` is advertised."""
        deadline = time.monotonic() + timeout
        while not set(topics) <= set(self.channels):
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(f'not advertised: {sorted(set(topics) - set(self.channels))}')
            self._handle(self.ws.recv(timeout=remaining))

    def subscribe(self, topics) -> None:
        subscriptions = []
        for topic in topics:
            sub_id = len(self._by_subscription) + 1
            self._by_subscription[sub_id] = self.channels[topic]
            subscriptions.append({'id': sub_id, 'channelId': self.channels[topic]['id']})
        self.ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subscriptions}))

    def receive_until(self, done, timeout: float = 30.0) -> None:
        """Read and decode messages until ``done(self.messages)`` is true."""
        deadline = time.monotonic() + timeout
        while not done(self.messages):
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                counts = {t: len(m) for t, m in self.messages.items()}
                raise TimeoutError(f'condition not met in {timeout} s; received {counts}')
            try:
                self._handle(self.ws.recv(timeout=min(remaining, 1.0)))
            except TimeoutError:
                continue

    def _handle(self, frame) -> None:
        if isinstance(frame, str):
            message = json.loads(frame)
            if message['op'] == 'serverInfo':
                self.server_info = message
            elif message['op'] == 'advertise':
                for channel in message['channels']:
                    self.channels[channel['topic']] = channel
            return
        if frame[0] != MESSAGE_DATA:
            return
        sub_id, _log_time = struct.unpack_from('<IQ', frame, 1)
        topic = self._by_subscription[sub_id]['topic']
        self.counts[topic] = self.counts.get(topic, 0) + 1
        self.bytes[topic] = self.bytes.get(topic, 0) + len(frame) - 13
        if self.keep:
            channel = self._by_subscription[sub_id]
            self.messages.setdefault(topic, []).append(decode(channel, frame[13:]))

    def receive_for(self, seconds: float) -> None:
        """Read (and, with ``keep``, decode) whatever arrives for ``seconds``."""
        deadline = time.monotonic() + seconds
        while (remaining := deadline - time.monotonic()) > 0:
            try:
                self._handle(self.ws.recv(timeout=remaining))
            except TimeoutError:
                return

    def close(self) -> None:
        self.ws.close()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog='view_probe', description='Subscribe to every channel of a Foxglove server.'
    )
    parser.add_argument('url', nargs='?', default='ws://127.0.0.1:8765')
    parser.add_argument('--seconds', type=float, default=5.0, help='how long to listen')
    parser.add_argument('--timeout', type=float, default=10.0, help='seconds to keep connecting')
    options = parser.parse_args(argv)
    try:
        client = FoxgloveClient(options.url, timeout=options.timeout, keep=False)
    except OSError as error:
        print(f'view_probe: cannot connect to {options.url}: {error}', file=sys.stderr)
        return 1
    try:
        client.receive_for(1.0)  # serverInfo and advertise
        client.subscribe(sorted(client.channels))
        client.receive_for(options.seconds)
    finally:
        client.close()
    print(f'{options.url} ({client.subprotocol}), {len(client.channels)} channels:')
    print(f'  {"topic":32} {"schema":34} {"msg/s":>7} {"kB/s":>9}')
    for topic, channel in sorted(client.channels.items()):
        rate = client.counts.get(topic, 0) / options.seconds
        kbps = client.bytes.get(topic, 0) / options.seconds / 1e3
        print(f'  {topic:32} {channel["schemaName"]:34} {rate:7.1f} {kbps:9.1f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())

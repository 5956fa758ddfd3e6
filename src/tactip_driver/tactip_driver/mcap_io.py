"""MCAP files with ROS 2 messages: schemas from installed .msg files, a safe writer, a tolerant
reader.

ROS-free. Messages travel as CDR bytes (what a raw subscription hands over and
what ``rclpy.serialization.serialize_message`` produces); each type's schema is
the ros2msg text ``ros2 bag`` writes: the type's .msg file, then every nested
type's .msg file after a line of 80 '=' and a ``MSG: pkg/Type`` line.
"""

from __future__ import annotations

import os
import re
import struct
from collections.abc import Iterator
from dataclasses import dataclass

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, SeekingReader
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer
from mcap_ros2.decoder import DecoderFactory
from tactile_common.interfaces import PRIMITIVES

SEPARATOR = '=' * 80
COMPRESSION = {
    'zstd': CompressionType.ZSTD,
    'lz4': CompressionType.LZ4,
    'none': CompressionType.NONE,
}


class McapIoError(Exception):
    """A recording cannot be written or read, or a message type has no definition; the text says
    why."""


def split_type(type_name: str) -> tuple[str, str]:
    """'pkg/msg/Type' or 'pkg/Type' -> ('pkg', 'Type')."""
    parts = type_name.split('/')
    if len(parts) == 3 and parts[1] == 'msg' and all(parts):
        return parts[0], parts[2]
    if len(parts) == 2 and all(parts):
        return parts[0], parts[1]
    raise McapIoError(f'not a message type name: {type_name!r} (expected pkg/msg/Type)')


def _msg_file(package: str, name: str) -> str:
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    try:
        share = get_package_share_directory(package)
    except PackageNotFoundError as error:
        raise McapIoError(
            f'no definition for {package}/msg/{name}: package {package!r} is not in the '
            f'ament index (AMENT_PREFIX_PATH)'
        ) from error
    path = os.path.join(share, 'msg', name + '.msg')
    if not os.path.isfile(path):
        raise McapIoError(f'no definition for {package}/msg/{name}: {path} does not exist')
    return path


def _field_types(package: str, text: str) -> list[tuple[str, str]]:
    """The (package, Type) of every non-primitive field of a .msg text, in order."""
    found = []
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        base = re.split(r'[\[<]', line.split()[0], maxsplit=1)[0]
        if base in PRIMITIVES:
            continue
        found.append(split_type(base) if '/' in base else (package, base))
    return found


def message_definition(type_name: str) -> str:
    """The ros2msg schema text of a type, with all nested types, read from the installed .msg
    files."""
    package, name = split_type(type_name)
    with open(_msg_file(package, name), encoding='utf-8') as handle:
        main_text = handle.read()
    sections = [main_text.rstrip('\n')]
    seen = {(package, name)}
    pending = _field_types(package, main_text)
    while pending:
        dependency = pending.pop(0)
        if dependency in seen:
            continue
        seen.add(dependency)
        with open(_msg_file(*dependency), encoding='utf-8') as handle:
            text = handle.read()
        sections.append(f'{SEPARATOR}\nMSG: {dependency[0]}/{dependency[1]}\n{text.rstrip()}')
        pending.extend(_field_types(dependency[0], text))
    return '\n'.join(sections) + '\n'


def _fsync_directory(directory: str) -> None:
    handle = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(handle)
    finally:
        os.close(handle)


class McapRecorder:
    """Write CDR messages to ``path + '.partial'``; ``close()`` writes the footer and renames it to
    ``path``.

    ``flush()`` ends the current chunk and fsyncs, so a recorder killed without
    ``close()`` leaves a ``.partial`` readable up to the last flushed chunk
    (``McapRecording`` reads it and says it is incomplete).
    """

    def __init__(
        self,
        path: str,
        compression: str = 'zstd',
        chunk_size: int = 4 * 1024 * 1024,
        overwrite: bool = False,
    ):
        self.path = os.path.abspath(os.fspath(path))
        self.partial = self.path + '.partial'
        if compression not in COMPRESSION:
            raise McapIoError(
                f'unknown compression {compression!r}; choose one of {", ".join(COMPRESSION)}'
            )
        directory = os.path.dirname(self.path)
        if not os.path.isdir(directory):
            raise McapIoError(
                f'cannot record to {self.path}: directory {directory} does not exist'
            )
        if os.path.exists(self.path) and not overwrite:
            raise McapIoError(
                f'{self.path} already exists; choose another name or allow overwriting'
            )
        try:
            self._stream = open(self.partial, 'wb')
        except OSError as error:
            raise McapIoError(f'cannot create {self.partial}: {error}') from error
        self._writer = Writer(
            self._stream, chunk_size=chunk_size, compression=COMPRESSION[compression]
        )
        self._writer.start(profile='ros2', library='tactip_driver record')
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        self.bytes_written = 0
        self.closed = False

    def add_topic(self, topic: str, type_name: str, metadata: dict | None = None) -> int:
        """Register a topic of type 'pkg/msg/Type' (schema from the .msg files); returns its
        channel id."""
        if topic in self._channels:
            return self._channels[topic]
        package, name = split_type(type_name)
        full_name = f'{package}/msg/{name}'
        if full_name not in self._schemas:
            self._schemas[full_name] = self._writer.register_schema(
                full_name, SchemaEncoding.ROS2, message_definition(full_name).encode()
            )
        channel = self._writer.register_channel(
            topic, MessageEncoding.CDR, self._schemas[full_name], metadata or {}
        )
        self._channels[topic] = channel
        self.counts[topic] = 0
        return channel

    def write(
        self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None
    ) -> None:
        """Append one CDR-serialised message of a registered topic."""
        channel = self._channels[topic]
        self._writer.add_message(
            channel,
            log_time=int(log_time_ns),
            data=bytes(data),
            publish_time=int(publish_time_ns if publish_time_ns else log_time_ns),
            sequence=self.counts[topic],
        )
        self.counts[topic] += 1
        self.bytes_written += len(data)

    def flush(self) -> None:
        """Close the current chunk and put everything so far on disk."""
        if not self.closed:
            self._writer.flush()
            os.fsync(self._stream.fileno())

    def close(self) -> str:
        """Write the summary and footer, fsync, and publish the file at ``path``; returns the
        path."""
        if self.closed:
            return self.path
        self.closed = True
        self._writer.finish()
        self._stream.flush()
        os.fsync(self._stream.fileno())
        self._stream.close()
        os.replace(self.partial, self.path)
        _fsync_directory(os.path.dirname(self.path))
        return self.path

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


@dataclass
class RecordedMessage:
    topic: str
    type_name: str  # 'pkg/msg/Type'
    data: bytes  # CDR
    log_time_ns: int
    publish_time_ns: int
    schema: object  # the mcap Schema record, for decode()


class McapRecording:
    """Read a recording's messages in log-time order; a file without a footer is read up to its
    last chunk.

    ``complete`` says whether the file has its summary and footer (a recorder
    that was killed leaves none). ``topics`` maps topic -> 'pkg/msg/Type'.
    """

    def __init__(self, path: str):
        self.path = os.fspath(path)
        if not os.path.isfile(self.path):
            raise McapIoError(f'no recording at {self.path}')
        self.complete = self._has_summary()
        self.topics = {}
        self.truncated_at = None
        for schema, channel in self._channels():
            self.topics[channel.topic] = schema.name if schema is not None else ''

    def _has_summary(self) -> bool:
        try:
            with open(self.path, 'rb') as handle:
                summary = SeekingReader(handle).get_summary()
            return summary is not None
        except (McapError, struct.error, ValueError, EOFError, OSError):
            return False

    def _channels(self):
        if self.complete:
            with open(self.path, 'rb') as handle:
                summary = SeekingReader(handle).get_summary()
            for channel in summary.channels.values():
                yield summary.schemas.get(channel.schema_id), channel
            return
        seen = set()
        for schema, channel, _ in self._stream_all():
            if channel.id not in seen:
                seen.add(channel.id)
                yield schema, channel

    def _stream_all(self):
        with open(self.path, 'rb') as handle:
            reader = NonSeekingReader(handle, validate_crcs=True)
            try:
                yield from reader.iter_messages(log_time_order=False)
            except (McapError, struct.error, ValueError, EOFError) as error:
                self.truncated_at = str(error) or type(error).__name__

    def messages(self, topics=None) -> Iterator[RecordedMessage]:
        """Every message (of ``topics``, default all) in log-time order."""
        wanted = None if topics is None else set(topics)
        if self.complete:
            handle = open(self.path, 'rb')
            try:
                source = SeekingReader(handle, validate_crcs=True).iter_messages(
                    topics=topics, log_time_order=True
                )
                for schema, channel, message in source:
                    yield self._record(schema, channel, message)
            finally:
                handle.close()
            return
        # File order: the order the recorder received the messages in.
        for schema, channel, message in self._stream_all():
            if wanted is None or channel.topic in wanted:
                yield self._record(schema, channel, message)

    @staticmethod
    def _record(schema, channel, message) -> RecordedMessage:
        if channel.message_encoding != MessageEncoding.CDR:
            raise McapIoError(
                f'topic {channel.topic}: message encoding {channel.message_encoding!r}, '
                f'only cdr (ROS 2) is supported'
            )
        if schema is None or schema.encoding != SchemaEncoding.ROS2:
            raise McapIoError(f'topic {channel.topic}: no ros2msg schema in the file')
        return RecordedMessage(
            channel.topic,
            schema.name,
            bytes(message.data),
            message.log_time,
            message.publish_time,
            schema,
        )


_DECODERS: dict = {}


def decode(message: RecordedMessage):
    """The message as a plain attribute object (fields by name), decoded with the file's own
    schema."""
    key = (message.schema.name, message.schema.data)
    if key not in _DECODERS:
        _DECODERS[key] = DecoderFactory().decoder_for(MessageEncoding.CDR, message.schema)
        if _DECODERS[key] is None:
            raise McapIoError(
                f'cannot decode {message.topic}: schema {message.schema.name!r} is not ros2msg'
            )
    return _DECODERS[key](message.data)

"""MCAP files: a sink that writes channels as they appear, and a reader that survives a missing footer.

Writing (``McapSink``): the ``mcap`` package's Writer, zstd chunks, schemas and
channels registered the first time a message needs them, metadata records
(name -> string map). ``flush()`` closes the chunk in progress and pushes it to
the operating system: what was flushed survives a SIGKILL of the writer (mcap
1.6 keeps the open chunk in memory). ``close()`` writes the summary and footer.

Reading (``read_mcap``): records in file order with ``mcap``'s StreamReader (a
non-seeking read, no summary or index needed), so a file cut short by a crash
reads back up to its last complete chunk; the result says whether the footer
was there and, if not, where and why reading stopped. Chunk CRCs are checked.
"""

from __future__ import annotations

import json
import os
import struct
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, TypeVar

import zstandard
from mcap.exceptions import McapError
from mcap.records import Channel, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from foundation.e2e import decode_on_key
from foundation.messages import Message as BusMessage
from foundation.messages import MessageError
from recording.channels import ChannelSpec, Outgoing

PROFILE = ""  # MCAP's profile field: "" = no ROS profile
LIBRARY = "sbw-teleop recorder (mcap-python)"
CHUNK_BYTES = 8 * 1024 * 1024  # larger than a flush period's data: the flush timer closes the chunks
M = TypeVar("M", bound=BusMessage)


class McapSink:
    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self._file: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 (closed in close())
        self._writer = Writer(self._file, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD)
        self._writer.start(PROFILE, LIBRARY)
        self._schemas: dict[tuple[str, bytes], int] = {}
        self._channels: dict[ChannelSpec, int] = {}
        self._closed = False

    def add_metadata(self, name: str, data: Mapping[str, object]) -> None:
        """A metadata record; values that are not strings are stored as JSON."""
        self._writer.add_metadata(name, {k: v if isinstance(v, str) else json.dumps(v) for k, v in data.items()})

    def write(self, message: Outgoing) -> None:
        if self._closed:
            raise ValueError("the recording is closed")
        channel_id = self._channels.get(message.channel)
        if channel_id is None:
            channel_id = self._register(message.channel)
        self._writer.add_message(
            channel_id,
            log_time=message.log_time_ns,
            data=message.data,
            publish_time=message.publish_time_ns,
            sequence=message.sequence & 0xFFFF_FFFF,
        )

    def _register(self, spec: ChannelSpec) -> int:
        schema_key = (spec.schema_name, spec.schema_data)
        schema_id = self._schemas.get(schema_key)
        if schema_id is None:
            schema_id = self._writer.register_schema(spec.schema_name, spec.schema_encoding, spec.schema_data)
            self._schemas[schema_key] = schema_id
        channel_id = self._writer.register_channel(spec.topic, spec.message_encoding, schema_id)
        self._channels[spec] = channel_id
        return channel_id

    def flush(self) -> None:
        if not self._closed:
            self._writer.flush()

    def close(self, summary: Mapping[str, object] | None = None) -> None:
        if self._closed:
            return
        if summary is not None:
            self.add_metadata("sbw.recording_summary", summary)
        self._writer.finish()
        self._closed = True
        self._file.close()


# -- reading ------------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class RecordedMessage:
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes


@dataclass
class RecordedChannel:
    topic: str
    schema_name: str
    schema_encoding: str
    schema: dict[str, Any] | None
    message_encoding: str
    messages: list[RecordedMessage] = field(default_factory=list)


@dataclass
class McapContents:
    path: Path
    size_bytes: int
    library: str = ""
    channels: list[RecordedChannel] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    complete: bool = False  # the footer was read: the writer closed the file
    stopped_because: str = ""  # why reading ended early ("" when complete)

    @property
    def truncated(self) -> bool:
        return not self.complete

    @property
    def message_count(self) -> int:
        return sum(len(c.messages) for c in self.channels)

    def channel(self, topic: str) -> RecordedChannel | None:
        return next((c for c in self.channels if c.topic == topic), None)

    def of_schema(self, schema_name: str) -> Iterator[RecordedChannel]:
        return (c for c in self.channels if c.schema_name == schema_name)

    def decoded(self, cls: type[M], topic: str | None = None) -> list[M]:
        """Every message of that type (on that topic, or on any), in receive order; invalid ones skipped."""
        rows: list[tuple[int, M]] = []
        for channel in self.of_schema(cls.SCHEMA):
            if topic is not None and channel.topic != topic:
                continue
            for m in channel.messages:
                try:
                    rows.append((m.log_time_ns, decode_on_key(cls, m.data, channel.topic)))
                except MessageError:
                    continue
        rows.sort(key=lambda row: row[0])
        return [message for _, message in rows]

    @property
    def time_span_s(self) -> float:
        times = [m.log_time_ns for c in self.channels for m in (c.messages[:1] + c.messages[-1:])]
        return (max(times) - min(times)) / 1e9 if times else 0.0


def read_mcap(path: str | os.PathLike[str]) -> McapContents:
    """Everything in the file up to its end or its first unreadable record."""
    path = Path(path)
    contents = McapContents(path, path.stat().st_size)
    schemas: dict[int, Schema] = {}
    by_id: dict[int, RecordedChannel] = {}
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, validate_crcs=True).records:
                if isinstance(record, Message):
                    channel = by_id.get(record.channel_id)
                    if channel is not None:
                        channel.messages.append(
                            RecordedMessage(record.log_time, record.publish_time, record.sequence, record.data)
                        )
                elif isinstance(record, Channel) and record.id not in by_id:  # the summary repeats them
                    by_id[record.id] = _channel(record, schemas.get(record.schema_id))
                    contents.channels.append(by_id[record.id])
                elif isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Metadata):
                    contents.metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Header):
                    contents.library = record.library
                elif isinstance(record, DataEnd | Footer):
                    contents.complete = contents.complete or isinstance(record, Footer)
        except (McapError, ValueError, EOFError, struct.error, zstandard.ZstdError) as exc:  # a cut or corrupt record
            contents.stopped_because = f"{type(exc).__name__} at byte {f.tell()} of {contents.size_bytes}"
    if not contents.complete and not contents.stopped_because:
        contents.stopped_because = "no footer"
    return contents


def _channel(record: Channel, schema: Schema | None) -> RecordedChannel:
    parsed = None
    if schema is not None and schema.encoding == "jsonschema":
        try:
            parsed = json.loads(schema.data)
        except ValueError:
            parsed = None
    return RecordedChannel(
        topic=record.topic,
        schema_name=schema.name if schema is not None else "",
        schema_encoding=schema.encoding if schema is not None else "",
        schema=parsed,
        message_encoding=record.message_encoding,
    )

"""An MCAP file chunk by chunk, in file order, for copies that keep whole chunks.

Each chunk comes with the channels its message indexes name, so a caller can drop a chunk
without decompressing it, or :meth:`InputChunk.open` it: decompress, list its records, and
decide whether it can be copied verbatim (only messages inside) or must be split.
"""

from __future__ import annotations

import io
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TYPE_CHECKING, TypeVar

from otas_logs.errors import InputLogError, one_line
from otas_logs.sources.detect import require_log_path
from otas_logs.sources.mcap_checks import check_same_channel, chunk_record, decompressed_chunk
from otas_logs.storage.objects import open_bytes
from otas_logs.storage.urls import Location, as_location

if TYPE_CHECKING:
    from mcap.records import Attachment, Channel, Chunk, Metadata, Schema

__all__ = [
    "ChunkMessage",
    "InputChunk",
    "OpenedChunk",
    "SummaryRecords",
    "iter_chunks",
    "read_summary",
    "require_summary",
]

_MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEAD = struct.Struct("<BQ")
_CHANNEL_ID = struct.Struct("<H")
_MESSAGE_FIELDS = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
# opcodes of the MCAP specification
_OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK, _OP_MESSAGE_INDEX = (
    0x02,
    0x03,
    0x04,
    0x05,
    0x06,
    0x07,
)
_OP_ATTACHMENT_INDEX, _OP_STATISTICS, _OP_METADATA_INDEX, _OP_DATA_END = 0x0A, 0x0B, 0x0D, 0x0F

_Record = TypeVar("_Record", "Metadata", "Attachment")


@dataclass(frozen=True)
class ChunkMessage:
    channel_id: int
    sequence: int
    log_time_ns: int
    publish_time_ns: int
    offset: int  # of the record in the uncompressed chunk
    data: memoryview


@dataclass(frozen=True)
class OpenedChunk:
    messages: list[ChunkMessage]
    only_messages: bool  # False: schema, channel or unknown records inside too

    def index(self) -> dict[int, list[tuple[int, int]]]:
        out: dict[int, list[tuple[int, int]]] = {}
        for m in self.messages:
            out.setdefault(m.channel_id, []).append((m.log_time_ns, m.offset))
        return out


@dataclass(frozen=True)
class InputChunk:
    path: Location
    chunk: Chunk  # still compressed
    channel_ids: frozenset[int] | None  # from the message indexes; None when the file has none

    def open(self, *, validate_crc: bool) -> OpenedChunk:
        return _walk(self.path, decompressed_chunk(self.path, self.chunk, validate_crc=validate_crc))


def iter_chunks(path: str | Location) -> Iterator[InputChunk]:
    """The chunks of an MCAP file in file order (records outside chunks are the caller's: the
    summary names the channels, metadata and attachments are copied separately).

    One read per record: mcap's StreamReader parses every message index entry field by field,
    which costs more than the rest of a re-prompting pass."""

    path = as_location(path)
    pending: tuple[Chunk, set[int]] | None = None
    with open_bytes(path) as stream:
        if stream.read(8) != _MAGIC:
            raise InputLogError(f"{path}: not an MCAP file")
        size = stream.seek(0, 2)  # from the open file: no second stat, no second request
        stream.seek(8)
        while True:
            offset = stream.tell()
            head = stream.read(9)
            if len(head) < 9:
                raise InputLogError(f"{path}: the file ends inside its data section (truncated?)")
            opcode, length = _RECORD_HEAD.unpack(head)
            if offset + 9 + length > size:  # before reading (allocating) what the record declares
                raise InputLogError(
                    f"{path}: the record at byte {offset} declares {length} bytes, past the end of the file "
                    "(truncated or damaged)"
                )
            if opcode == _OP_MESSAGE_INDEX and pending is not None:
                if length < 2:
                    raise InputLogError(f"{path}: a damaged message index record at byte {offset}")
                pending[1].add(_CHANNEL_ID.unpack(stream.read(2))[0])
                stream.seek(length - 2, 1)
                continue
            if pending is not None:
                yield InputChunk(path, pending[0], frozenset(pending[1]) or None)
                pending = None
            if opcode == _OP_CHUNK:
                pending = (chunk_record(path, offset, stream.read(length)), set())
            elif opcode in (_OP_DATA_END, _OP_FOOTER):
                return
            else:
                stream.seek(length, 1)


@dataclass(frozen=True)
class SummaryRecords:
    """The summary section's definitions and extras, without parsing its chunk indexes."""

    schemas: dict[int, Schema]  # by id
    channels: dict[int, Channel]  # by id
    metadata: list[Metadata]  # in file order
    attachments: list[Attachment]  # in file order
    start_ns: int | None = None  # the first message's log time, from the statistics record
    message_counts: dict[int, int] | None = None  # per channel id, from it; None: no statistics record


def read_summary(path: str | Location) -> SummaryRecords | None:
    """Schemas, channels, metadata and attachments of an MCAP file from its summary; None when the
    file has no summary section (incomplete)."""
    from mcap.data_stream import ReadDataStream  # noqa: PLC0415
    from mcap.records import (  # noqa: PLC0415
        Attachment,
        AttachmentIndex,
        Channel,
        Metadata,
        MetadataIndex,
        Schema,
        Statistics,
    )

    path = as_location(path)
    with open_bytes(path) as stream:
        if stream.read(8) != _MAGIC:
            raise InputLogError(f"{path}: not an MCAP file")
        stream.seek(0, 2)
        size = stream.tell()
        if size < 8 + 29 + 8:
            return None
        stream.seek(size - 8 - 29)
        opcode, _, summary_start, _, _ = struct.unpack("<BQQQI", stream.read(29))
        if opcode != _OP_FOOTER or not summary_start:
            return None
        if not 8 <= summary_start <= size - 8 - 29:
            raise InputLogError(f"{path}: the footer points its summary outside the file (damaged)")
        stream.seek(summary_start)
        section = stream.read(size - 8 - 29 - summary_start)
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        metadata_at: list[int] = []
        attachments_at: list[int] = []
        start_ns = None
        message_counts = None
        pos = 0
        while pos + 9 <= len(section):
            opcode, length = _RECORD_HEAD.unpack_from(section, pos)
            body = ReadDataStream(io.BytesIO(section[pos + 9 : pos + 9 + length]))
            if opcode == _OP_SCHEMA:
                schema = Schema.read(body)
                schemas[schema.id] = schema
            elif opcode == _OP_CHANNEL:
                channel = Channel.read(body)
                check_same_channel(path, channels.setdefault(channel.id, channel), channel)
            elif opcode == _OP_STATISTICS:
                stats = Statistics.read(body)
                start_ns = stats.message_start_time if stats.message_count else None
                message_counts = dict(stats.channel_message_counts)
            elif opcode == _OP_METADATA_INDEX:
                metadata_at.append(MetadataIndex.read(body).offset)
            elif opcode == _OP_ATTACHMENT_INDEX:
                attachments_at.append(AttachmentIndex.read(body).offset)
            pos += 9 + length
        metadata = [_record_at(stream, size, offset, Metadata) for offset in metadata_at]
        attachments = [_record_at(stream, size, offset, Attachment) for offset in attachments_at]
    return SummaryRecords(schemas, channels, metadata, attachments, start_ns, message_counts)


def require_summary(path: str | Location) -> SummaryRecords:
    """:func:`read_summary`, with one-line errors for a damaged or incomplete file."""
    from mcap.exceptions import McapError  # noqa: PLC0415

    location = as_location(path)
    if isinstance(location, Path):
        require_log_path(location)  # a missing file, a FIFO, a symlink loop: say so, never wait
    try:
        summary = read_summary(path)
    except (OSError, ValueError, OverflowError, struct.error, McapError) as err:  # mcap's readers raise these
        raise InputLogError(f"{path}: cannot read its summary section ({one_line(err)})") from err
    if summary is None:
        raise InputLogError(f"{path}: no summary section (an incomplete file?); annotate the log again")
    return summary


def _record_at(stream: IO[bytes], size: int, offset: int, record_type: type[_Record]) -> _Record:
    from mcap.data_stream import ReadDataStream  # noqa: PLC0415

    stream.seek(offset)
    _, length = _RECORD_HEAD.unpack(stream.read(9))
    if offset + 9 + length > size:  # an index pointing past the end: struct.error below, not a huge read
        raise struct.error(f"the {record_type.__name__.lower()} record at byte {offset} runs past the end")
    return record_type.read(ReadDataStream(io.BytesIO(stream.read(length))))


def _walk(path: Location, data: bytes) -> OpenedChunk:
    view = memoryview(data)
    messages, only_messages, pos = [], True, 0
    while pos < len(data):
        if pos + 9 > len(data):
            raise InputLogError(f"{path}: a chunk ends inside a record header")
        opcode, length = _RECORD_HEAD.unpack_from(data, pos)
        body = pos + 9
        if body + length > len(data):
            raise InputLogError(f"{path}: a chunk record runs past the chunk")
        if opcode == _OP_MESSAGE:
            if length < 22:
                raise InputLogError(f"{path}: a chunk holds a message record of {length} bytes (damaged)")
            channel_id, sequence, log_time, publish_time = _MESSAGE_FIELDS.unpack_from(data, body)
            messages.append(
                ChunkMessage(
                    channel_id, sequence, log_time, publish_time, pos, view[body + 22 : body + length]
                )
            )
        else:
            only_messages = False
        pos = body + length
    return OpenedChunk(messages, only_messages)

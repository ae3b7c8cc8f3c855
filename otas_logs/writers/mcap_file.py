"""MCAP writing at the record level, from mcap's own record classes, with two things
``mcap.writer.Writer`` cannot do:

- lanes: a chunk only ever holds messages of one lane, so annotate keeps the copied input, its
  annotations and its tokens in separate chunks, and ``prompt`` can later drop or copy each chunk
  whole;
- verbatim chunks: a chunk of another file is written as it is (compressed bytes and CRC), with
  the channel ids it was written with kept.

Schema and channel records go in the data section outside chunks and are repeated in the summary;
statistics, chunk, attachment and metadata indexes and summary offsets are written like mcap's writer.
"""

from __future__ import annotations

import struct
import zlib
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import IO

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.writer import CompressionType

__all__ = ["McapFileWriter", "VerbatimChunk", "encode_chunk"]

_MAGIC = b"\x89MCAP0\r\n"
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel, sequence, log, publish
_CHUNK_HEAD = struct.Struct("<BQQQQI")  # opcode, record length, start, end, size, crc


@dataclass(frozen=True)
class VerbatimChunk:
    """A chunk read from another file, to be written unchanged; ``index`` lists its messages as
    ``channel_id -> [(log_time_ns, offset in the uncompressed chunk)]``."""

    chunk: Chunk
    index: dict[int, list[tuple[int, int]]]

    @property
    def log_time_ns(self) -> int:
        return self.chunk.message_start_time

    @property
    def message_count(self) -> int:
        return sum(len(entries) for entries in self.index.values())


@dataclass
class _OpenChunk:
    lane: str = ""
    data: bytearray = field(default_factory=bytearray)
    index: dict[int, list[tuple[int, int]]] = field(default_factory=lambda: defaultdict(list))
    start_ns: int = 0
    end_ns: int = 0
    count: int = 0

    def add(
        self, channel_id: int, log_time: int, publish_time: int, sequence: int, data: bytes | memoryview
    ) -> None:
        if not self.count:
            self.start_ns = self.end_ns = log_time
        self.index[channel_id].append((log_time, len(self.data)))
        self.data += _MESSAGE_HEAD.pack(
            Opcode.MESSAGE, 22 + len(data), channel_id, sequence, log_time, publish_time
        )
        self.data += data
        self.start_ns, self.end_ns = min(self.start_ns, log_time), max(self.end_ns, log_time)
        self.count += 1

    def encode(self, compression: CompressionType) -> VerbatimChunk:
        compressed, name = _compress(self.data, compression)
        record = Chunk(
            compression=name,
            data=compressed,
            message_start_time=self.start_ns,
            message_end_time=self.end_ns,
            uncompressed_crc=zlib.crc32(self.data),
            uncompressed_size=len(self.data),
        )
        return VerbatimChunk(record, dict(self.index))


def encode_chunk(
    messages: Sequence[tuple[int, int, int, int, bytes | memoryview]],
    compression: CompressionType = CompressionType.LZ4,
) -> VerbatimChunk:
    """A finished chunk of ``(channel_id, log_time, publish_time, sequence, data)`` messages, for
    :meth:`McapFileWriter.add_chunk`; pure, so another thread can do the compressing."""
    chunk = _OpenChunk()
    for message in messages:
        chunk.add(*message)
    return chunk.encode(compression)


class McapFileWriter:
    """Write an MCAP file to an open binary stream: :meth:`start`, records, :meth:`finish`."""

    def __init__(
        self,
        stream: IO[bytes],
        *,
        chunk_size: int = 1024 * 1024,
        compression: CompressionType = CompressionType.LZ4,
    ) -> None:
        self._stream = stream
        self._chunk_size = chunk_size
        self._compression = compression
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = defaultdict(int)
        self._time_range: tuple[int, int] | None = None
        self._open = _OpenChunk()
        self._attachments = 0
        self._metadata = 0

    # -- definitions ---------------------------------------------------------------------------
    def start(self, *, profile: str, library: str) -> None:
        self._stream.write(_MAGIC)
        self._write_record(Header(profile=profile, library=library))

    def add_schema(self, name: str, encoding: str, data: bytes, *, schema_id: int | None = None) -> int:
        schema_id = schema_id if schema_id is not None else max(self._schemas, default=0) + 1
        if schema_id in self._schemas or not 0 < schema_id < 1 << 16:
            raise ValueError(f"schema id {schema_id} is taken or out of range")
        self._schemas[schema_id] = schema = Schema(id=schema_id, name=name, encoding=encoding, data=data)
        self._write_record(schema)
        return schema_id

    def add_channel(
        self,
        topic: str,
        message_encoding: str,
        schema_id: int,
        metadata: dict[str, str],
        *,
        channel_id: int | None = None,
    ) -> int:
        channel_id = channel_id if channel_id is not None else max(self._channels, default=0) + 1
        if channel_id in self._channels or not 0 <= channel_id < 1 << 16:
            raise ValueError(f"channel id {channel_id} is taken or out of range")
        if schema_id and schema_id not in self._schemas:
            raise ValueError(f"channel {topic!r}: schema id {schema_id} was not added")
        channel = Channel(
            id=channel_id,
            topic=topic,
            message_encoding=message_encoding,
            schema_id=schema_id,
            metadata=dict(metadata),
        )
        self._channels[channel_id] = channel
        self._write_record(channel)
        return channel_id

    # -- messages ------------------------------------------------------------------------------
    def add_message(
        self,
        channel_id: int,
        *,
        log_time: int,
        publish_time: int,
        sequence: int,
        data: bytes | memoryview,
        lane: str = "",
    ) -> None:
        """Append to the open chunk of ``lane``; a message of another lane closes the open chunk."""
        if channel_id not in self._channels:
            raise ValueError(f"channel id {channel_id} was not added")
        chunk = self._open
        if chunk.count and chunk.lane != lane:
            self._close_chunk()
            chunk = self._open
        chunk.lane = lane
        chunk.add(channel_id, log_time, publish_time, sequence, data)
        self._counted(channel_id, 1, log_time, log_time)
        if len(chunk.data) >= self._chunk_size:
            self._close_chunk()

    def add_chunk(self, verbatim: VerbatimChunk) -> None:
        """Write another file's chunk as it is; its channels must have been added with their ids."""
        missing = sorted(set(verbatim.index) - set(self._channels))
        if missing:
            raise ValueError(f"chunk holds messages of channel ids {missing}, which were not added")
        self._close_chunk()
        for channel_id, entries in verbatim.index.items():
            times = [t for t, _ in entries]
            self._counted(channel_id, len(times), min(times), max(times))
        self._write_chunk(verbatim.chunk, verbatim.index)

    # -- extras and end ------------------------------------------------------------------------
    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._close_chunk()
        offset = self._stream.tell()
        length = self._write_record(Metadata(name=name, metadata=dict(data)))
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=length, name=name))
        self._metadata += 1

    def add_attachment(
        self, *, name: str, media_type: str, data: bytes, log_time: int, create_time: int
    ) -> None:
        self._close_chunk()
        offset = self._stream.tell()
        record = Attachment(
            create_time=create_time, log_time=log_time, name=name, media_type=media_type, data=data
        )
        length = self._write_record(record)
        self._attachment_indexes.append(
            AttachmentIndex(
                offset=offset,
                length=length,
                create_time=create_time,
                log_time=log_time,
                data_size=len(data),
                name=name,
                media_type=media_type,
            )
        )
        self._attachments += 1

    def finish(self) -> None:
        self._close_chunk()
        self._write_record(DataEnd(data_section_crc=0))
        summary_start = self._stream.tell()
        builder = RecordBuilder()
        offsets: list[SummaryOffset] = []
        groups: list[tuple[Opcode, list]] = [
            (Opcode.SCHEMA, list(self._schemas.values())),
            (Opcode.CHANNEL, list(self._channels.values())),
            (Opcode.STATISTICS, [self._statistics()]),
            (Opcode.CHUNK_INDEX, self._chunk_indexes),
            (Opcode.ATTACHMENT_INDEX, self._attachment_indexes),
            (Opcode.METADATA_INDEX, self._metadata_indexes),
        ]
        for opcode, records in groups:
            group_start = builder.count
            for record in records:
                record.write(builder)
            if builder.count > group_start:
                offsets.append(
                    SummaryOffset(opcode, summary_start + group_start, builder.count - group_start)
                )
        offset_start = summary_start + builder.count
        for offset in offsets:
            offset.write(builder)
        summary = builder.end()
        footer_head = struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, offset_start)
        crc = zlib.crc32(footer_head, zlib.crc32(summary))
        self._stream.write(summary)
        self._write_record(
            Footer(summary_start=summary_start, summary_offset_start=offset_start, summary_crc=crc)
        )
        self._stream.write(_MAGIC)

    # -- internals -----------------------------------------------------------------------------
    def _counted(self, channel_id: int, messages: int, start_ns: int, end_ns: int) -> None:
        self._counts[channel_id] += messages
        lo, hi = self._time_range or (start_ns, end_ns)
        self._time_range = (min(lo, start_ns), max(hi, end_ns))

    def _statistics(self) -> Statistics:
        start, end = self._time_range or (0, 0)
        return Statistics(
            message_count=sum(self._counts.values()),
            schema_count=len(self._schemas),
            channel_count=len(self._channels),
            attachment_count=self._attachments,
            metadata_count=self._metadata,
            chunk_count=len(self._chunk_indexes),
            message_start_time=start,
            message_end_time=end,
            channel_message_counts=dict(self._counts),
        )

    def _close_chunk(self) -> None:
        chunk = self._open
        if not chunk.count:
            return
        self._open = _OpenChunk()
        encoded = chunk.encode(self._compression)
        self._write_chunk(encoded.chunk, encoded.index)

    def _write_chunk(self, chunk: Chunk, index: dict[int, list[tuple[int, int]]]) -> None:
        # header fields by hand and the (large) data written straight to the stream: no extra copy
        name = chunk.compression.encode()
        start = self._stream.tell()
        length = 8 + 8 + 8 + 4 + 4 + len(name) + 8 + len(chunk.data)
        self._stream.write(
            _CHUNK_HEAD.pack(
                Opcode.CHUNK,
                length,
                chunk.message_start_time,
                chunk.message_end_time,
                chunk.uncompressed_size,
                chunk.uncompressed_crc,
            )
        )
        self._stream.write(struct.pack("<I", len(name)) + name + struct.pack("<Q", len(chunk.data)))
        self._stream.write(chunk.data)
        index_start = self._stream.tell()
        builder = RecordBuilder()
        offsets = {}
        for channel_id in sorted(index):
            offsets[channel_id] = index_start + builder.count
            MessageIndex(channel_id=channel_id, records=index[channel_id]).write(builder)
        self._stream.write(builder.end())
        self._chunk_indexes.append(
            ChunkIndex(
                message_start_time=chunk.message_start_time,
                message_end_time=chunk.message_end_time,
                chunk_start_offset=start,
                chunk_length=9 + length,
                message_index_offsets=offsets,
                message_index_length=self._stream.tell() - index_start,
                compression=chunk.compression,
                compressed_size=len(chunk.data),
                uncompressed_size=chunk.uncompressed_size,
            )
        )

    def _write_record(self, record: McapRecord) -> int:
        builder = RecordBuilder()
        record.write(builder)
        data = builder.end()
        self._stream.write(data)
        return len(data)


def _compress(data: bytes | bytearray, compression: CompressionType) -> tuple[bytes, str]:
    if compression == CompressionType.LZ4:
        import lz4.frame  # noqa: PLC0415

        return lz4.frame.compress(data), "lz4"
    if compression == CompressionType.ZSTD:
        import zstandard  # noqa: PLC0415

        return zstandard.compress(data), "zstd"
    return bytes(data), ""  # mcap's Chunk holds bytes

"""Damaged MCAP files built record by record (mcap's record classes), or patched at known offsets."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

from mcap.data_stream import RecordBuilder
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    Schema,
    Statistics,
)

MAGIC = b"\x89MCAP0\r\n"
SCHEMA = Schema(id=1, name="std_msgs/msg/String", encoding="ros2msg", data=b"string data")
CHANNEL = Channel(id=1, topic="/a", message_encoding="cdr", schema_id=1, metadata={})


def record(r: object) -> bytes:
    builder = RecordBuilder()
    r.write(builder)  # type: ignore[attr-defined]
    return bytes(builder.end())


def cdr_string(text: str) -> bytes:
    raw = text.encode() + b"\0"
    return b"\x00\x01\x00\x00" + struct.pack("<I", len(raw)) + raw


def messages(count: int = 3, channel_id: int = 1) -> bytes:
    """Message records (the records of an uncompressed chunk)."""
    return b"".join(
        record(
            Message(
                channel_id=channel_id,
                sequence=i,
                log_time=i * 1000,
                publish_time=i * 1000,
                data=cdr_string(f"m{i}"),
            )
        )
        for i in range(count)
    )


def indexed_file(
    path: Path,
    chunks: list[tuple[str, bytes, int]],
    *,
    schemas: tuple[Schema, ...] = (SCHEMA,),
    channels: tuple[Channel, ...] = (CHANNEL,),
    crc: bool = False,
) -> Path:
    """An indexed MCAP: each chunk (compression, data as stored, declared uncompressed size), its
    chunk index, and the schemas and channels in the summary; no message indexes."""
    out = bytearray(MAGIC + record(Header(profile="ros2", library="test")))
    indexes = []
    for compression, data, size in chunks:
        start = len(out)
        crc_value = zlib.crc32(data) if crc and not compression else 0
        out += record(
            Chunk(
                compression=compression,
                data=data,
                message_start_time=0,
                message_end_time=3000,
                uncompressed_crc=crc_value,
                uncompressed_size=size,
            )
        )
        indexes.append(
            ChunkIndex(
                chunk_length=len(out) - start,
                chunk_start_offset=start,
                compression=compression,
                compressed_size=len(data),
                message_start_time=0,
                message_end_time=3000,
                message_index_length=0,
                message_index_offsets={},
                uncompressed_size=size,
            )
        )
    out += record(DataEnd(0))
    summary_start = len(out)
    for s in schemas:
        out += record(s)
    for c in channels:
        out += record(c)
    out += record(
        Statistics(
            attachment_count=0,
            channel_count=len(channels),
            channel_message_counts={},
            chunk_count=len(chunks),
            message_count=3 * len(chunks),
            message_end_time=3000,
            message_start_time=0,
            metadata_count=0,
            schema_count=len(schemas),
        )
    )
    for index in indexes:
        out += record(index)
    out += record(Footer(summary_start, 0, 0)) + MAGIC
    path.write_bytes(bytes(out))
    return path


def patched(path: Path, out: Path, old: bytes, new: bytes) -> Path:
    """``path`` with every occurrence of ``old`` (it must occur) replaced by ``new`` of the same length."""
    data = path.read_bytes()
    assert len(old) == len(new) and old in data
    out.write_bytes(data.replace(old, new))
    return out

"""Summarise an MCAP file without loading it: from its index when it has one, else by streaming.

Indexed files are summarised from the summary section and the message index records that follow
each chunk (exact per-topic counts and time spans, no chunk is decompressed). Files without a
usable summary (unindexed, or truncated by a crashed recorder) are read once from the start; what
was recovered is stated in a warning.
"""

from __future__ import annotations

import io
import struct
from collections.abc import Iterator
from typing import IO

from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import (
    Attachment,
    Channel,
    Header,
    Message,
    MessageIndex,
    Metadata,
    Schema,
    Statistics,
)
from mcap.stream_reader import StreamReader
from mcap.summary import Summary

from otas_logs.errors import InputLogError, one_line
from otas_logs.sources.mcap_checks import check_indexed, check_same_channel, check_stream, mcap_errors
from otas_logs.sources.summary import LogSummary, TopicStats, TopicSummary
from otas_logs.storage.objects import open_bytes
from otas_logs.storage.ranged import is_ranged
from otas_logs.storage.urls import Location

__all__ = ["scan_mcap"]


def scan_mcap(path: Location) -> LogSummary:
    with open_bytes(path) as stream:
        try:
            reader = SeekingReader(stream)
            header = reader.get_header()
        except (McapError, ValueError, struct.error, OverflowError) as err:
            raise InputLogError(f"{path}: not a readable MCAP file ({err})") from err
        summary, problem = _try_summary(reader)
        if summary is not None and summary.statistics is not None:
            stats = summary.statistics
            if stats.message_count == 0 or (summary.chunk_indexes and _all_chunks_indexed(summary)):
                # what the messages' read trusts: refused here, before any command starts work
                check_indexed(path, stream, summary)
                return _from_index(path, stream, header, summary, stats)
        check_stream(path, stream)
        return _from_stream(path, stream, problem)


def _try_summary(reader: SeekingReader) -> tuple[Summary | None, str]:
    try:
        summary = reader.get_summary()
    # garbage where the footer should be
    except (McapError, ValueError, OSError, struct.error, OverflowError) as err:
        return None, f"summary unreadable ({type(err).__name__})"
    if summary is None:
        return None, "no summary section"
    if summary.statistics is None:
        return None, "no statistics in the summary"
    if summary.statistics.message_count and not summary.chunk_indexes:
        return None, "no chunk index"
    return summary, "no message index"


def _all_chunks_indexed(summary: Summary) -> bool:
    return all(ci.message_index_offsets for ci in summary.chunk_indexes)


def _from_index(
    path: Location, stream: IO[bytes], header: Header, summary: Summary, stats: Statistics
) -> LogSummary:
    per_channel = {cid: TopicStats() for cid in summary.channels}
    if is_ranged(stream):
        _spans_from_chunk_indexes(summary, per_channel)
    else:
        _spans_from_message_indexes(path, stream, summary, per_channel)
    topics = tuple(
        _topic(
            summary.channels[cid], summary.schemas, per_channel[cid], stats.channel_message_counts.get(cid, 0)
        )
        for cid in sorted(summary.channels, key=lambda c: summary.channels[c].topic)
    )
    empty = stats.message_count == 0
    return LogSummary(
        path=str(path),
        format="mcap",
        profile=header.profile,
        library=header.library,
        indexed=True,
        message_count=stats.message_count,
        start_ns=None if empty else stats.message_start_time,
        end_ns=None if empty else stats.message_end_time,
        topics=topics,
        attachments=tuple(a.name for a in summary.attachment_indexes),
        metadata=tuple(m.name for m in summary.metadata_indexes),
    )


def _spans_from_chunk_indexes(summary: Summary, per_channel: dict[int, TopicStats]) -> None:
    """In object storage, the summary alone (a request per chunk's message index would cost
    minutes on a long log): a topic's first and last times are those of its chunks."""
    for index in summary.chunk_indexes:
        for cid in index.message_index_offsets:
            per_channel.setdefault(cid, TopicStats()).add_span(
                index.message_start_time, index.message_end_time, 0
            )


def _spans_from_message_indexes(
    path: Location, stream: IO[bytes], summary: Summary, per_channel: dict[int, TopicStats]
) -> None:
    for chunk_index in summary.chunk_indexes:
        stream.seek(chunk_index.chunk_start_offset + chunk_index.chunk_length)
        block = stream.read(chunk_index.message_index_length)  # check_indexed: inside the file
        for record in _message_indexes(path, chunk_index.chunk_start_offset, block):
            if record.records:
                times = [t for t, _ in record.records]
                entry = per_channel.setdefault(record.channel_id, TopicStats())
                entry.add_span(min(times), max(times), len(times))


def _message_indexes(path: Location, chunk_at: int, block: bytes) -> Iterator[MessageIndex]:
    """The MessageIndex records of the block that follows a chunk (opcode, length, body each)."""
    data = ReadDataStream(io.BytesIO(block))
    while data.count < len(block):
        try:
            opcode, length = data.read1(), data.read8()
            if length > len(block) - data.count:  # a length past the block (up to 2**64) is no read size
                raise McapError(f"a record of {length} bytes where {len(block) - data.count} are left")
            body = ReadDataStream(io.BytesIO(data.read(length)))
            record = MessageIndex.read(body) if opcode == Opcode.MESSAGE_INDEX else None
        except (McapError, struct.error, ValueError, OverflowError) as err:
            raise InputLogError(
                f"{path}: the message index after the chunk at byte {chunk_at} is damaged "
                f"({type(err).__name__}: {one_line(err)})"
            ) from err
        if record is not None:
            yield record


def _topic(channel: Channel, schemas: dict[int, Schema], stats: TopicStats, count: int) -> TopicSummary:
    schema = schemas.get(channel.schema_id)
    return TopicSummary(
        topic=channel.topic,
        type=schema.name if schema is not None else "",
        count=count,
        first_ns=stats.first_ns,
        last_ns=stats.last_ns,
        message_encoding=channel.message_encoding,
    )


def _from_stream(path: Location, stream: IO[bytes], problem: str) -> LogSummary:
    """One pass over the records; stops cleanly at a truncated or corrupt tail."""
    header: Header | None = None
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    per_channel: dict[int, TopicStats] = {}
    attachments: list[str] = []
    metadata: list[str] = []
    complete, stop_reason = True, ""
    with mcap_errors(path):  # a CRC mismatch, text that is not UTF-8, a chunk that does not decompress
        try:
            for record in StreamReader(stream, validate_crcs=True).records:
                if isinstance(record, Message):
                    per_channel.setdefault(record.channel_id, TopicStats()).add(record.log_time)
                elif isinstance(record, Channel):
                    check_same_channel(path, channels.setdefault(record.id, record), record)
                elif isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Header):
                    header = record
                elif isinstance(record, Attachment):
                    attachments.append(record.name)
                elif isinstance(record, Metadata):
                    metadata.append(record.name)
        except EndOfFile:
            complete, stop_reason = False, "the file is truncated (it ends mid-record)"
        except (McapError, struct.error) as err:
            complete, stop_reason = False, f"a corrupt record stopped the read ({one_line(err)})"
    total = sum(s.count for s in per_channel.values())
    if complete:
        warning = f"{path.name}: {problem}; read by streaming the whole file ({total} messages)"
    else:
        warning = (
            f"{path.name}: {problem}; read by streaming: {stop_reason}; {total} complete messages recovered"
        )
    topics = tuple(
        _topic(
            channels[cid],
            schemas,
            per_channel.get(cid, TopicStats()),
            per_channel.get(cid, TopicStats()).count,
        )
        for cid in sorted(channels, key=lambda c: channels[c].topic)
    )
    firsts = [s.first_ns for s in per_channel.values() if s.first_ns is not None]
    lasts = [s.last_ns for s in per_channel.values() if s.last_ns is not None]
    return LogSummary(
        path=str(path),
        format="mcap",
        profile=header.profile if header else None,
        library=header.library if header else None,
        indexed=False,
        message_count=total,
        start_ns=min(firsts) if firsts else None,
        end_ns=max(lasts) if lasts else None,
        topics=topics,
        attachments=tuple(attachments),
        metadata=tuple(metadata),
        warnings=(warning,),
    )

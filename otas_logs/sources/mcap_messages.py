"""Messages of an MCAP file: indexed reads in log-time order, streaming recovery otherwise."""

from __future__ import annotations

import heapq
import json
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import IO, Any

from mcap.exceptions import EndOfFile, McapError
from mcap.reader import NonSeekingReader, SeekingReader
from mcap.records import Channel, Schema

from otas_logs.errors import OtasError, SchemaError, one_line
from otas_logs.ros.fast_tf import for_type
from otas_logs.ros.idl import ros2idl_store_from_schema
from otas_logs.ros.ros1_to_ros2 import ros1_store_from_schema
from otas_logs.sources.foxglove import as_ros
from otas_logs.sources.log_message import LogMessage
from otas_logs.sources.mcap_checks import check_indexed, check_same_channel, check_stream, mcap_errors
from otas_logs.sources.read_window import ReadWindow, planned_chunks, topic_windows
from otas_logs.storage.objects import open_bytes
from otas_logs.storage.ranged import plan_reads
from otas_logs.storage.urls import Location

__all__ = ["OpenedMcap", "iter_mcap", "open_mcap"]


@dataclass(frozen=True)
class OpenedMcap:
    """An MCAP file ready to iterate: by its index when it has a usable one, else by streaming."""

    reader: SeekingReader | NonSeekingReader
    indexed: bool
    reason: str  # why it is streamed, when it is


def open_mcap(path: Location, stream: IO[bytes]) -> OpenedMcap:
    """The one way messages are read from an MCAP file (frames and passthrough copies alike): the
    summary when it has chunk indexes, else a stream from the start. Either way the file's records
    are checked first, before mcap allocates what the file declares or looks up ids it never checks."""
    try:
        seeking = SeekingReader(stream, validate_crcs=True)
        summary = seeking.get_summary()
    except (McapError, ValueError, OSError, struct.error) as err:
        summary, reason = None, f"summary unreadable ({type(err).__name__})"
    else:
        reason = "no summary section" if summary is None else "no chunk index"
    if summary is not None and summary.chunk_indexes:
        check_indexed(path, stream, summary)
        return OpenedMcap(seeking, True, "")
    check_stream(path, stream)
    stream.seek(0)
    return OpenedMcap(NonSeekingReader(stream, validate_crcs=True), False, reason)


def iter_mcap(
    path: Location, topics: frozenset[str], warnings: list[str], window: ReadWindow | None = None
) -> Iterator[LogMessage]:
    """The messages of ``topics`` in log-time order; with ``window``, an indexed file is read only
    around it (``sources.read_window``), an unindexed one from the start."""
    decoders = _Decoders(path)
    with open_bytes(path) as stream:
        opened = open_mcap(path, stream)
        with mcap_errors(path):
            if opened.indexed:
                assert isinstance(opened.reader, SeekingReader)  # indexed: open_mcap made it seeking
                for schema, channel, message in _indexed(
                    opened.reader, stream, topics, window or ReadWindow()
                ):
                    yield decoders.message(schema, channel, message.log_time, message.data)
                return
            yield from _stream(
                path, opened.reader, topics=topics, decoders=decoders, reason=opened.reason, warnings=warnings
            )


def _indexed(
    reader: SeekingReader, stream: IO[bytes], topics: frozenset[str], window: ReadWindow
) -> Iterator[tuple[Schema | None, Channel, Any]]:
    summary = reader.get_summary()
    split = topic_windows(summary, topics, window)
    # log_time_order=True streams chunk by chunk; False would load every message first
    runs = []
    if split.dense:
        runs.append(
            reader.iter_messages(
                topics=split.dense,
                starting_at=split.start_ns,
                ending_before=split.end_ns,
                log_time_order=True,
            )
        )
    if split.sparse:
        runs.append(reader.iter_messages(topics=split.sparse, log_time_order=True))
    plan_reads(stream, planned_chunks(summary, split))
    if len(runs) == 1:
        yield from runs[0]
        return
    yield from heapq.merge(*runs, key=lambda item: item[2].log_time)


def _stream(
    path: Location,
    reader: SeekingReader | NonSeekingReader,
    *,
    topics: frozenset[str],
    decoders: _Decoders,
    reason: str,
    warnings: list[str],
) -> Iterator[LogMessage]:
    count = 0
    try:
        # file order: streaming in log-time order would sort (and hold) the whole file
        for schema, channel, message in reader.iter_messages(topics=topics, log_time_order=False):
            count += 1
            yield decoders.message(schema, channel, message.log_time, message.data)
    except (EndOfFile, McapError, struct.error) as err:
        what = "truncated" if isinstance(err, EndOfFile) else f"corrupt ({one_line(err)})"
        warnings.append(
            f"{path.name}: {reason}; read by streaming; the file is {what}: "
            f"{count} complete messages recovered on the selected topics"
        )
        return
    warnings.append(f"{path.name}: {reason}; read by streaming the whole file ({count} messages)")


class _Decoders:
    """One decoder per channel: mcap_ros2 for cdr + ros2msg, rosbags for ros1 + ros1msg."""

    def __init__(self, path: Location) -> None:
        self._path = path
        self._by_channel: dict[int, tuple[Channel, Callable[[bytes], Any]]] = {}

    def message(self, schema: Schema | None, channel: Channel, log_time_ns: int, data: bytes) -> LogMessage:
        known = self._by_channel.get(channel.id)
        if known is None:
            known = self._by_channel[channel.id] = (channel, self._make(schema, channel))
        elif known[0] is not channel:  # a stream may repeat or redefine the id
            check_same_channel(self._path, known[0], channel)
            known = self._by_channel[channel.id] = (channel, known[1])  # the next compare is by identity
        return LogMessage(channel.topic, schema.name if schema else "", log_time_ns, data, known[1])

    def _make(self, schema: Schema | None, channel: Channel) -> Callable[[bytes], Any]:
        try:
            return as_ros(schema.name if schema else "", self._decoder(schema, channel))
        except OtasError:
            raise
        except Exception as err:  # mcap_ros2 and rosbags raise their own types on a bad definition
            name = schema.name if schema else ""
            raise SchemaError(
                f"{self._path}: topic {channel.topic!r}: the definition of {name!r} does not parse "
                f"({type(err).__name__}: {one_line(err)})"
            ) from err

    def _decoder(self, schema: Schema | None, channel: Channel) -> Callable[[bytes], Any]:
        if schema is None:
            raise SchemaError(f"{self._path}: topic {channel.topic!r} has no schema, cannot decode it")
        if channel.message_encoding == "cdr" and schema.encoding == "ros2msg":
            from mcap_ros2.decoder import DecoderFactory  # noqa: PLC0415

            decoder = DecoderFactory().decoder_for(channel.message_encoding, schema)
            if decoder is not None:
                return for_type(schema.name, decoder)
        if channel.message_encoding == "protobuf" and schema.encoding == "protobuf":
            from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoders  # noqa: PLC0415

            decoder = ProtobufDecoders().decoder_for(channel.message_encoding, schema)
            if decoder is not None:
                return decoder
        if channel.message_encoding == "json":
            return json.loads
        if channel.message_encoding == "cdr" and schema.encoding == "ros2idl":
            return _ros2idl_decoder(schema)
        if channel.message_encoding == "ros1" and schema.encoding == "ros1msg":
            return _ros1_decoder(schema)
        raise SchemaError(
            f"{self._path}: topic {channel.topic!r}: cannot decode {channel.message_encoding!r} messages "
            f"with {schema.encoding!r} schema {schema.name!r} (supported: cdr/ros2msg, cdr/ros2idl, "
            "ros1/ros1msg, protobuf, json)"
        )


def _ros2idl_decoder(schema: Schema) -> Callable[[bytes], Any]:

    store, name = ros2idl_store_from_schema(schema.name, schema.data.decode())
    return lambda raw: store.deserialize_cdr(raw, name)


def _ros1_decoder(schema: Schema) -> Callable[[bytes], Any]:

    store, name = ros1_store_from_schema(schema.name, schema.data.decode())
    return lambda raw: store.deserialize_ros1(raw, name)

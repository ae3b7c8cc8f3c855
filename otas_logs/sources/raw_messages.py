"""Every message of a log as raw bytes with its schema and channel, for passthrough copies.

MCAP messages are copied exactly, except ROS 1 ones (``ros1`` encoding); ROS 2 bag messages are CDR
already and get a rosbag2-style schema. ROS 1 messages, from ``.bag`` files or MCAP, become ROS 2
messages (``ros.ros1_to_ros2``): the output is a ROS 2 MCAP. The parts of a split recording are
merged in log-time order.
"""

from __future__ import annotations

import dataclasses
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from otas_logs.errors import InputLogError, SchemaError, one_line
from otas_logs.ros.msgdef import rosbag2_message_definition
from otas_logs.ros.ros1_to_ros2 import Ros1ToRos2, ros1_store_from_schema
from otas_logs.sources.detect import LogFormat
from otas_logs.sources.log_input import LogLike, as_log_input, merge_parts
from otas_logs.sources.mcap_checks import check_same_channel, describe
from otas_logs.sources.mcap_chunks import read_summary
from otas_logs.sources.mcap_messages import open_mcap
from otas_logs.sources.rosbags_io import open_rosbags_reader, rosbags_messages
from otas_logs.storage.objects import open_bytes
from otas_logs.storage.urls import Location, local_path

if TYPE_CHECKING:
    from mcap.reader import McapReader
    from mcap.records import Channel, Message, Schema

    from otas_logs.ros.ros1_to_ros2 import Ros1ToRos2

__all__ = ["RawChannel", "RawMessage", "iter_raw_messages", "mcap_extras"]


@dataclass(frozen=True)
class RawChannel:
    topic: str
    message_encoding: str
    metadata: dict[str, str]
    schema_name: str
    schema_encoding: str
    schema_data: bytes

    @classmethod
    def from_mcap(cls, channel: Channel, schema: Schema | None) -> RawChannel:
        """From mcap's Channel and Schema records (schema None: a schemaless channel)."""
        return cls(
            channel.topic,
            channel.message_encoding,
            dict(channel.metadata),
            schema.name if schema else "",
            schema.encoding if schema else "",
            bytes(schema.data) if schema else b"",
        )


@dataclass(frozen=True)
class RawMessage:
    channel: RawChannel
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes


def iter_raw_messages(log: LogLike) -> Iterator[RawMessage]:
    """All messages in log-time order (file order for unindexed MCAP, which is what it recovers)."""
    source = as_log_input(log)
    if source.format is LogFormat.MCAP:
        yield from merge_parts(source, _iter_mcap, lambda m: m.log_time_ns)
        return
    merged = merge_parts(
        source, lambda p: _iter_rosbags(local_path(p), source.format), lambda m: m.log_time_ns
    )
    if not source.is_split:
        yield from merged
        return
    for sequence, message in enumerate(merged):  # one count over all parts, as one recording has
        yield dataclasses.replace(message, sequence=sequence)


def _iter_mcap(path: Location) -> Iterator[RawMessage]:

    channels: dict[int, tuple[Channel, RawChannel, Callable[[bytes], bytes]]] = {}
    with open_bytes(path) as stream:
        opened = open_mcap(path, stream)
        reader, indexed = opened.reader, opened.indexed
        for schema, channel, message in _records(path, reader, indexed=indexed):
            known = channels.get(channel.id)
            if known is None:
                known = channels[channel.id] = (channel, *_mcap_channel(path, channel, schema))
            elif known[0] is not channel:  # a stream may repeat or redefine the id
                check_same_channel(path, known[0], channel)
                known = channels[channel.id] = (channel, *known[1:])  # the next compare is by identity
            _, raw, convert = known
            yield RawMessage(
                raw, message.log_time, message.publish_time, message.sequence, convert(bytes(message.data))
            )


def _records(
    path: Location, reader: McapReader, *, indexed: bool
) -> Iterator[tuple[Schema | None, Channel, Message]]:
    """mcap's (schema, channel, message) tuples; what it raises on damaged data as one line."""
    from mcap.exceptions import McapError  # noqa: PLC0415

    try:
        # file order without an index: log-time order would load the whole file first
        yield from reader.iter_messages(log_time_order=indexed)
    except (McapError, struct.error) as err:
        if indexed:  # its chunks were checked: not a truncated tail but damage
            damage = describe(path, err)
            if damage is None:  # never: both types are read errors
                raise
            raise damage from err
        # a truncated tail: the frame reader already warned about it; keep what was read
    except Exception as err:  # CRC mismatch, text that is not UTF-8, a chunk that does not decompress
        mapped = describe(path, err)
        if mapped is None:
            raise
        raise mapped from err


def _mcap_channel(
    path: Location, channel: Channel, schema: Schema | None
) -> tuple[RawChannel, Callable[[bytes], bytes]]:
    """The channel as copied, and what its messages go through: nothing, or ROS 1 to ROS 2."""
    if not (channel.message_encoding == "ros1" and schema is not None and schema.encoding == "ros1msg"):
        return RawChannel.from_mcap(channel, schema), _unchanged

    try:
        store, msgtype = ros1_store_from_schema(schema.name, schema.data.decode())
    except Exception as err:  # rosbags' parser raises its own types on a bad definition
        raise SchemaError(
            f"{path}: topic {channel.topic!r}: the definition of {schema.name!r} does not parse "
            f"({type(err).__name__}: {one_line(err)})"
        ) from err
    converter = Ros1ToRos2(store)
    text = converter.schema_text(msgtype)
    raw = RawChannel(channel.topic, "cdr", dict(channel.metadata), msgtype, "ros2msg", text.encode())
    return raw, lambda data: converter.convert(msgtype, data)


def _unchanged(data: bytes) -> bytes:
    return data


def _iter_rosbags(path: Path, fmt: LogFormat) -> Iterator[RawMessage]:

    reader = open_rosbags_reader(path, fmt, decode=True)
    ros1 = Ros1ToRos2(reader.typestore) if fmt is LogFormat.ROSBAG1 else None
    try:
        channels: dict[int, RawChannel] = {}
        for c in reader.connections:
            try:
                text = (
                    ros1.schema_text(c.msgtype)
                    if ros1 is not None
                    else rosbag2_message_definition(c.msgtype, reader.typestore)
                )
            except SchemaError:
                raise SchemaError(f"{path}: {c.topic}: no definition for {c.msgtype}") from None
            channels[c.id] = RawChannel(c.topic, "cdr", {}, c.msgtype, "ros2msg", text.encode())
        for seq, (connection, timestamp_ns, raw) in enumerate(rosbags_messages(reader, path, fmt)):
            data = _ros1_as_cdr(ros1, path, connection, raw) if ros1 is not None else bytes(raw)
            yield RawMessage(channels[connection.id], timestamp_ns, timestamp_ns, seq, data)
    finally:
        reader.close()


def _ros1_as_cdr(ros1: Ros1ToRos2, path: Path, connection: Any, raw: bytes) -> bytes:
    try:
        return ros1.convert(connection.msgtype, raw)
    except (struct.error, ValueError, IndexError) as err:  # a message shorter than its type says
        raise InputLogError(
            f"{path}: {connection.topic}: corrupt {connection.msgtype} message ({one_line(err)})"
        ) from err


def mcap_extras(log: LogLike) -> tuple[list, list]:
    """The metadata and attachment records of an MCAP log (empty for other containers); of a split
    recording, those of every part, each distinct record once (recorders repeat them per part)."""
    source = as_log_input(log)
    if source.format is not LogFormat.MCAP:
        return [], []
    metadata: dict[tuple, Any] = {}
    attachments: dict[tuple, Any] = {}
    for path in source.parts:
        part_metadata, part_attachments = _part_extras(path)
        for m in part_metadata:
            metadata.setdefault((m.name, tuple(sorted(m.metadata.items()))), m)
        for a in part_attachments:
            attachments.setdefault((a.name, a.media_type, a.log_time, bytes(a.data)), a)
    return list(metadata.values()), list(attachments.values())


def _part_extras(path: Location) -> tuple[list, list]:
    from mcap.reader import make_reader  # noqa: PLC0415

    try:
        summary = read_summary(path)  # from the summary's indexes: no scan of the chunk indexes
        if summary is not None:
            return list(summary.metadata), list(summary.attachments)
        with open_bytes(path) as stream:  # no summary: mcap scans the data section
            reader = make_reader(stream)
            return list(reader.iter_metadata()), list(reader.iter_attachments())
    except Exception:
        return [], []

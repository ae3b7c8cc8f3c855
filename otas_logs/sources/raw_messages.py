"""Every message of a log as raw bytes with its schema and channel, for passthrough copies.

MCAP messages are copied exactly (any profile or encoding). ROS 2 bag messages are CDR already and
get a rosbag2-style schema; ROS 1 messages are converted to CDR by rosbags (the output is a ROS 2
MCAP), with schema texts generated from the bag's own definitions.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from otas_logs.errors import InputLogError, SchemaError
from otas_logs.sources.detect import LogFormat, detect_log_format

__all__ = ["RawMessage", "iter_raw_messages", "mcap_extras"]


@dataclass(frozen=True)
class RawChannel:
    topic: str
    message_encoding: str
    metadata: dict[str, str]
    schema_name: str
    schema_encoding: str
    schema_data: bytes

    @classmethod
    def from_mcap(cls, channel: Any, schema: Any | None) -> RawChannel:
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


def iter_raw_messages(path: str | Path) -> Iterator[RawMessage]:
    """All messages in log-time order (file order for unindexed MCAP, which is what it recovers)."""
    path = Path(path)
    fmt = detect_log_format(path)
    if fmt is LogFormat.MCAP:
        yield from _iter_mcap(path)
    else:
        yield from _iter_rosbags(path, fmt)


def _iter_mcap(path: Path) -> Iterator[RawMessage]:
    from mcap.exceptions import McapError  # noqa: PLC0415
    from mcap.reader import NonSeekingReader, SeekingReader  # noqa: PLC0415

    channels: dict[int, RawChannel] = {}
    with open(path, "rb") as stream:
        try:
            reader = SeekingReader(stream, validate_crcs=True)
            summary = reader.get_summary()
        except (McapError, ValueError, OSError, struct.error):
            summary = None
        indexed = summary is not None and bool(summary.chunk_indexes)
        if not indexed:
            stream.seek(0)
            reader = NonSeekingReader(stream, validate_crcs=True)
        try:
            # file order without an index: log-time order would load the whole file first
            for schema, channel, message in reader.iter_messages(log_time_order=indexed):
                raw = channels.get(channel.id)
                if raw is None:
                    raw = channels[channel.id] = RawChannel.from_mcap(channel, schema)
                yield RawMessage(
                    raw, message.log_time, message.publish_time, message.sequence, bytes(message.data)
                )
        except (McapError, struct.error):
            return  # a truncated tail: the frame reader already warned about it; keep what was read
        except ValueError as err:  # CRC mismatch
            raise InputLogError(f"{path}: CRC check failed, the file is corrupt ({err})") from err


def _iter_rosbags(path: Path, fmt: LogFormat) -> Iterator[RawMessage]:
    from otas_logs.ros.msgdef import rosbag2_message_definition  # noqa: PLC0415
    from otas_logs.sources.messages import open_any_reader  # noqa: PLC0415

    reader = open_any_reader(path, fmt)
    try:
        channels: dict[int, RawChannel] = {}
        for c in reader.connections:
            try:
                text = rosbag2_message_definition(c.msgtype, reader.typestore)
            except SchemaError:
                raise SchemaError(f"{path}: {c.topic}: no definition for {c.msgtype}") from None
            channels[c.id] = RawChannel(c.topic, "cdr", {}, c.msgtype, "ros2msg", text.encode())
        ros1 = fmt is LogFormat.ROSBAG1
        store = reader.typestore
        for seq, (connection, timestamp_ns, raw) in enumerate(reader.messages()):
            # ROS 1: decode and re-encode as CDR with the bag's own definitions, which the schema
            # text above was generated from (ROS 1 headers keep their seq field).
            data = (
                bytes(store.serialize_cdr(reader.deserialize(raw, connection.msgtype), connection.msgtype))
                if ros1
                else bytes(raw)
            )
            yield RawMessage(channels[connection.id], timestamp_ns, timestamp_ns, seq, data)
    except (struct.error, ValueError, OSError) as err:
        raise InputLogError(f"{path}: corrupt {fmt.value} data ({err})") from err
    finally:
        reader.close()


def mcap_extras(path: str | Path) -> tuple[list, list]:
    """The metadata and attachment records of an MCAP file (empty for other containers)."""
    from mcap.reader import make_reader  # noqa: PLC0415

    from otas_logs.sources.mcap_chunks import read_summary  # noqa: PLC0415

    path = Path(path)
    if detect_log_format(path) is not LogFormat.MCAP:
        return [], []
    try:
        summary = read_summary(path)  # from the summary's indexes: no scan of the chunk indexes
        if summary is not None:
            return list(summary.metadata), list(summary.attachments)
        with open(path, "rb") as stream:  # no summary: mcap scans the data section
            reader = make_reader(stream)
            return list(reader.iter_metadata()), list(reader.iter_attachments())
    except Exception:
        return [], []

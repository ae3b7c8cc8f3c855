"""Damaged copies of otas-logs' own outputs (annotated logs, maps): messages and metadata records
edited the way a half-copy, another tool or a crafted file would leave them."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mcap.reader import make_reader
from mcap.writer import Writer

from otas_logs.ros.typestore import ros2_typestore

# (topic, CDR bytes) -> new bytes; (record name, its string values) -> new values
MessageEdit = Callable[[str, bytes], bytes]
MetadataEdit = Callable[[str, dict[str, str]], dict[str, str]]


def rewrite_mcap(
    source: Path,
    target: Path,
    *,
    messages: MessageEdit | None = None,
    metadata: MetadataEdit | None = None,
    drop: str | None = None,
    chunk_size: int = 1024 * 1024,
) -> Path:
    """``source`` written again by mcap's own writer (channel records inside its chunks), less the
    topic ``drop``, each message and metadata record through the edits (the first message of each
    topic only, for messages: enough to be met at once)."""
    seen: set[str] = set()
    with open(source, "rb") as src, open(target, "wb") as dst:
        reader = make_reader(src)
        writer = Writer(dst, chunk_size=chunk_size)
        writer.start(profile="ros2")
        ids: dict[int, int] = {}
        for schema, channel, message in reader.iter_messages():
            if channel.topic == drop:
                continue
            if channel.id not in ids:
                schema_id = writer.register_schema(schema.name, schema.encoding, schema.data)
                ids[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schema_id, dict(channel.metadata)
                )
            data = bytes(message.data)
            if messages is not None and channel.topic not in seen:
                seen.add(channel.topic)
                data = messages(channel.topic, data)
            writer.add_message(ids[channel.id], message.log_time, data, message.publish_time)
        for record in reader.iter_metadata():
            values = dict(record.metadata)
            writer.add_metadata(record.name, metadata(record.name, values) if metadata else values)
        writer.finish()
    return target


def edit_fields(topic: str, kind: str, **fields: Any) -> MessageEdit:
    """Set fields of the first message on ``topic`` (decoded and encoded with the type ``kind``)."""

    def edit(on: str, data: bytes) -> bytes:
        if on != topic:
            return data
        store = ros2_typestore()
        msg = store.deserialize_cdr(data, kind)
        for name, value in fields.items():
            setattr(msg, name, value)
        return bytes(store.serialize_cdr(msg, kind))

    return edit


def replace_bytes(topic: str, change: Callable[[bytes], bytes]) -> MessageEdit:
    """The first message on ``topic`` as ``change`` makes it (truncated, garbage, a lying length)."""
    return lambda on, data: change(data) if on == topic else data


def edit_provenance(**values: Any) -> MetadataEdit:
    """``otas_provenance`` entries replaced (JSON for what is not a string; a ``None`` value
    removes the key)."""

    def edit(name: str, record: dict[str, str]) -> dict[str, str]:
        if name != "otas_provenance":
            return record
        out = dict(record)
        for key, value in values.items():
            if value is None:
                out.pop(key, None)
            else:
                out[key] = value if isinstance(value, str) else json.dumps(value)
        return out

    return edit

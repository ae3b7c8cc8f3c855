"""A ROS 2 MCAP writer that records like rosbag2: cdr messages, rosbag2-style schema texts and
``offered_qos_profiles`` channel metadata.

Messages are rosbags message objects serialised with the shared type store, or raw CDR bytes
for passthrough.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import IO, Any

from mcap.writer import CompressionType

from otas_logs import __version__
from otas_logs.errors import SchemaError
from otas_logs.ros.msgdef import rosbag2_message_definition
from otas_logs.ros.typestore import ros2_typestore
from otas_logs.writers.mcap_file import McapFileWriter, VerbatimChunk, encode_chunk

__all__ = ["QOS_DEFAULT", "QOS_LATCHED", "Ros2McapWriter"]

_INFINITE = "    sec: 9223372036\n    nsec: 854775807\n"


def _qos_yaml(*, durability: int, reliability: int = 1) -> str:
    # rmw enums: reliability 1 reliable; durability 1 transient_local, 2 volatile; history 3 unknown
    return (
        f"- history: 3\n  depth: 0\n  reliability: {reliability}\n  durability: {durability}\n"
        f"  deadline:\n{_INFINITE}  lifespan:\n{_INFINITE}  liveliness: 1\n"
        f"  liveliness_lease_duration:\n{_INFINITE}  avoid_ros_namespace_conventions: false\n"
    )


QOS_DEFAULT = _qos_yaml(durability=2)
QOS_LATCHED = _qos_yaml(durability=1)  # /tf_static and other latched topics


@dataclass(frozen=True)
class _Topic:
    channel_id: int
    type_name: str


class Ros2McapWriter:
    """Write ROS 2 messages to an open binary stream; call :meth:`finish` at the end."""

    def __init__(
        self,
        stream: IO[bytes],
        *,
        chunk_size: int = 1024 * 1024,
        compression: CompressionType = CompressionType.LZ4,
    ) -> None:
        self._writer = McapFileWriter(stream, chunk_size=chunk_size, compression=compression)
        self._compression = compression
        self._writer.start(profile="ros2", library=f"otas-logs {__version__}")
        self._schemas: dict[str, int] = {}
        self._foreign_schemas: dict[tuple[str, str, bytes], int] = {}
        self._topics: dict[str, _Topic] = {}
        self._store = ros2_typestore()

    def add_topic(self, topic: str, type_name: str, *, qos: str = QOS_DEFAULT) -> None:
        """Declare a topic with its type, e.g. ``("/tf", "tf2_msgs/msg/TFMessage")``."""
        if topic in self._topics:
            raise SchemaError(f"topic {topic!r} declared twice")
        schema_id = self._schemas.get(type_name)
        if schema_id is None:
            text = rosbag2_message_definition(type_name, self._store)
            schema_id = self._writer.add_schema(type_name, "ros2msg", text.encode())
            self._schemas[type_name] = schema_id
        channel_id = self._writer.add_channel(topic, "cdr", schema_id, {"offered_qos_profiles": qos})
        self._topics[topic] = _Topic(channel_id, type_name)

    def add_foreign_topic(self, channel: Any, *, channel_id: int | None = None) -> None:
        """Declare a topic copied from another log (a ``RawChannel``): its own schema and metadata.

        ``channel_id`` keeps the id it had there, which verbatim chunks of that log need."""
        if channel.topic in self._topics:
            raise SchemaError(f"topic {channel.topic!r} declared twice")
        schema_id = 0  # schemaless channels keep schema id 0
        if channel.schema_name or channel.schema_data:
            key = (channel.schema_name, channel.schema_encoding, channel.schema_data)
            schema_id = self._foreign_schemas.get(key, 0)
            if not schema_id:
                schema_id = self._writer.add_schema(*key)
                self._foreign_schemas[key] = schema_id
        channel_id = self._writer.add_channel(
            channel.topic, channel.message_encoding, schema_id, channel.metadata, channel_id=channel_id
        )
        self._topics[channel.topic] = _Topic(channel_id, channel.schema_name)

    def has_topic(self, topic: str) -> bool:
        return topic in self._topics

    def write(
        self, topic: str, message: Any, *, log_time_ns: int, publish_time_ns: int | None = None
    ) -> None:
        """Serialise a rosbags message object and write it on a declared topic."""
        entry = self._topic(topic)
        data = self._store.serialize_cdr(message, entry.type_name)
        self.write_raw(topic, bytes(data), log_time_ns=log_time_ns, publish_time_ns=publish_time_ns)

    def write_raw(
        self,
        topic: str,
        data: bytes | memoryview,
        *,
        log_time_ns: int,
        publish_time_ns: int | None = None,
        sequence: int = 0,
        lane: str = "",
    ) -> None:
        """Write already serialised bytes; log and publish times are explicit, never the clock.

        Messages of different ``lane`` values never share a chunk."""
        entry = self._topic(topic)
        publish = log_time_ns if publish_time_ns is None else publish_time_ns
        self._writer.add_message(
            entry.channel_id,
            log_time=log_time_ns,
            publish_time=publish,
            sequence=sequence,
            data=data,
            lane=lane,
        )

    def encode_chunk(
        self, messages: list[tuple[str, bytes | memoryview]], *, log_time_ns: int
    ) -> VerbatimChunk:
        """Serialised messages of declared topics as one finished chunk (callable on any thread,
        for :meth:`write_chunk` on the writing one)."""
        return encode_chunk(
            [(self._topic(t).channel_id, log_time_ns, log_time_ns, 0, data) for t, data in messages],
            self._compression,
        )

    def topic_of(self, channel_id: int) -> str:
        return next(t for t, entry in self._topics.items() if entry.channel_id == channel_id)

    def write_chunk(self, chunk: VerbatimChunk) -> None:
        """Copy a chunk of another log unchanged (its topics declared with their ids there)."""
        self._writer.add_chunk(chunk)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._writer.add_metadata(name, data)

    def add_attachment(self, name: str, media_type: str, data: bytes, *, log_time_ns: int) -> None:
        self._writer.add_attachment(
            name=name, media_type=media_type, data=data, log_time=log_time_ns, create_time=log_time_ns
        )

    def finish(self) -> None:
        self._writer.finish()

    def _topic(self, topic: str) -> _Topic:
        try:
            return self._topics[topic]
        except KeyError:
            raise SchemaError(f"topic {topic!r} was not declared with add_topic") from None

"""ROS 1 messages as ROS 2 messages: what a ROS 2 MCAP can carry of a ROS 1 log.

A ROS 2 MCAP holds CDR messages with ``ros2msg`` schemas, and a ``ros2msg`` schema may not use ROS 1's
upper-case field names (CameraInfo's ``D K R P``); rosbags also reads an MCAP as all-CDR, so ROS 1
channels cannot simply be copied next to the annotations. A ROS 1 message whose type ROS 2 Humble
defines is migrated to that definition (rosbags' migration: fields matched by name and type, so
``D K R P`` become ``d k r p``, and the header loses ``seq``); any other type is re-encoded as CDR
with its own definition.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from otas_logs.ros.msgdef import rosbag2_message_definition
from otas_logs.ros.typestore import ros2_typestore

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

__all__ = ["Ros1ToRos2", "ros1_store_from_schema"]


def ros1_store_from_schema(schema_name: str, text: str) -> tuple[Typestore, str]:
    """A type store holding a ``ros1msg`` schema's definitions, and the type's ``pkg/msg/Name``."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # noqa: PLC0415

    store = get_typestore(Stores.EMPTY)
    name = schema_name if "/msg/" in schema_name else schema_name.replace("/", "/msg/", 1)
    store.register(get_types_from_msg(text, name))
    return store, name


class Ros1ToRos2:
    """Converts ROS 1 messages of ``source`` (a type store with the log's own definitions)."""

    def __init__(self, source: Typestore) -> None:
        self.source = source
        self.target = ros2_typestore()
        self._cache: dict[str, object] = {}
        self._converters: dict[str, Callable[[bytes], bytes]] = {}

    def migrates(self, msgtype: str) -> bool:
        """Whether ROS 2 defines ``msgtype``, so messages take its ROS 2 definition."""
        return msgtype in self.target.fielddefs

    def schema_text(self, msgtype: str) -> str:
        """The ``ros2msg`` schema text the converted messages are written with."""
        store = self.target if self.migrates(msgtype) else self.source
        return rosbag2_message_definition(msgtype, store)

    def convert(self, msgtype: str, raw: bytes) -> bytes:
        converter = self._converters.get(msgtype)
        if converter is None:
            converter = self._converters[msgtype] = self._converter(msgtype)
        return converter(raw)

    def _converter(self, msgtype: str) -> Callable[[bytes], bytes]:
        from rosbags.convert.converter import is_same_wireformat, migrate_message  # noqa: PLC0415

        source, target = self.source, self.target
        if not self.migrates(msgtype):
            return lambda raw: bytes(source.serialize_cdr(source.deserialize_ros1(raw, msgtype), msgtype))
        if is_same_wireformat(source, target, msgtype, msgtype):
            return lambda raw: bytes(target.ros1_to_cdr(raw, msgtype))

        def migrate(raw: bytes) -> bytes:
            message: Any = migrate_message(
                source, target, msgtype, msgtype, self._cache, source.deserialize_ros1(raw, msgtype)
            )
            return bytes(target.serialize_cdr(message, msgtype))

        return migrate

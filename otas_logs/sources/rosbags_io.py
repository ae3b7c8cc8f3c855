"""The one way this package opens a ROS 1 ``.bag`` or a ROS 2 bag with rosbags, and reads its messages.

``decode=False`` opens the container's own reader (counts, times, raw bytes: ``info`` and the split
part index never need the message types); ``decode=True`` adds a type store of the bag's own
definitions that deserialises the messages (rosbags' ``AnyReader`` for ROS 2 bags; for ROS 1 bags
the same done here, since ``AnyReader`` takes a file for a ROS 1 bag only when its name ends in
``.bag``, and the format is told by the first bytes). Both wrap every rosbags, sqlite and YAML
error in one line that names the file.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from otas_logs.errors import InputLogError, one_line
from otas_logs.sources.detect import LogFormat

__all__ = ["open_rosbags_reader", "rosbags_messages"]


def open_rosbags_reader(path: Path, fmt: LogFormat, *, decode: bool = False) -> Any:
    """An opened rosbags reader of ``path`` (a ROS 1 bag or a ROS 2 bag); errors name the path.

    The rosbags readers share the interface used here (``connections``, ``messages``,
    ``start_time``, ``duration``, ``message_count``, ``close``); ``decode`` adds ``typestore`` and
    ``deserialize``."""
    try:
        reader = _reader_class(fmt, decode)([path] if decode else path)
        reader.open()
    except Exception as err:  # rosbags raises ReaderError and friends, sqlite errors, YAML errors
        raise InputLogError(f"{path}: cannot be read as {fmt.value} ({one_line(err)})") from err
    return reader


class _Ros1Decoding:
    """rosbags' ROS 1 reader, with ``typestore`` and ``deserialize`` from the bag's definitions."""

    def __init__(self, paths: list[Path]) -> None:
        from rosbags.rosbag1 import Reader as Rosbag1Reader  # noqa: PLC0415

        self._reader = Rosbag1Reader(paths[0])
        self.typestore: Any = None

    def open(self) -> None:
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # noqa: PLC0415

        self._reader.open()
        types: dict[str, Any] = {}
        for connection in self._reader.connections:
            types.update(get_types_from_msg(connection.msgdef.data, connection.msgtype))
        self.typestore = get_typestore(Stores.EMPTY)
        self.typestore.register(types)

    def deserialize(self, raw: bytes, msgtype: str) -> Any:
        return self.typestore.deserialize_ros1(raw, msgtype)

    def __getattr__(self, name: str) -> Any:  # connections, messages, start_time, close, ...
        return getattr(self._reader, name)


def _reader_class(fmt: LogFormat, decode: bool) -> Any:
    # Imported on use: rosbags is not needed to import the package or to read MCAP.
    if decode and fmt is LogFormat.ROSBAG1:
        return _Ros1Decoding
    if decode:
        from rosbags.highlevel import AnyReader  # noqa: PLC0415

        return AnyReader
    if fmt is LogFormat.ROSBAG1:
        from rosbags.rosbag1 import Reader as Rosbag1Reader  # noqa: PLC0415

        return Rosbag1Reader
    from rosbags.rosbag2 import Reader as Rosbag2Reader  # noqa: PLC0415

    return Rosbag2Reader


def rosbags_messages(
    reader: Any, path: Path, fmt: LogFormat, connections: Sequence[Any] | None = None
) -> Iterator[tuple[Any, int, bytes]]:
    """``(connection, log_time_ns, raw)`` of ``reader`` in log-time order (only ``connections`` when
    given); a damaged chunk or row, which surfaces only while reading, is one line naming the file."""
    try:
        messages = reader.messages() if connections is None else reader.messages(connections=connections)
        yield from messages
    except Exception as err:  # rosbags, struct, sqlite, decompression errors
        raise InputLogError(f"{path}: corrupt {fmt.value} data ({one_line(err)})") from err

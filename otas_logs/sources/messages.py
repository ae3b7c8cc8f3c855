"""One stream of decoded messages from any supported log, in log-time order, memory bounded.

MCAP is read with the mcap library (indexed: chunk by chunk in log-time order; unindexed or
truncated: streamed from the start, with a warning of what was recovered) and decoded with
mcap_ros2 (cdr) or rosbags (ROS 1 messages in MCAP). ROS 1 bags and ROS 2 bags go through rosbags.
The parts of a split recording are merged in log-time order (``sources.log_input``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

from otas_logs.ros.fast_tf import for_type
from otas_logs.sources.detect import LogFormat
from otas_logs.sources.foxglove import as_ros
from otas_logs.sources.log_input import LogInput, LogLike, as_log_input, merge_parts
from otas_logs.sources.log_message import LogMessage
from otas_logs.sources.mcap_messages import iter_mcap
from otas_logs.sources.read_window import ReadWindow
from otas_logs.sources.rosbags_io import open_rosbags_reader, rosbags_messages
from otas_logs.storage.urls import Location, local_path

__all__ = ["MessageStream", "open_message_stream"]


class MessageStream:
    """Iterate once over the messages of ``topics``; ``warnings`` fills in while iterating."""

    def __init__(self, log: LogInput, topics: Iterable[str], window: ReadWindow | None = None) -> None:
        self.log = log
        self.topics = frozenset(topics)
        self.window = window or ReadWindow()
        self.warnings: list[str] = []

    @property
    def format(self) -> LogFormat:
        return self.log.format

    def __iter__(self) -> Iterator[LogMessage]:
        """Every message of the topics (with a window, at least those an MCAP holds around it)."""
        return merge_parts(self.log, self._part, lambda m: m.log_time_ns)

    def _part(self, path: Location) -> Iterator[LogMessage]:
        if self.format is LogFormat.MCAP:
            return iter_mcap(path, self.topics, self.warnings, self.window)
        return _iter_rosbags(local_path(path), self.format, self.topics)


def open_message_stream(log: LogLike, topics: Iterable[str]) -> MessageStream:
    """The messages of ``topics`` in ``log`` (a path, or the parts of one split recording)."""
    return MessageStream(as_log_input(log), topics)


def _iter_rosbags(path: Path, fmt: LogFormat, topics: frozenset[str]) -> Iterator[LogMessage]:
    reader = open_rosbags_reader(path, fmt, decode=True)
    try:
        connections = [c for c in reader.connections if c.topic in topics]
        decoders = {c.id: _rosbags_decoder(reader, c.msgtype, fmt) for c in connections}
        for connection, timestamp_ns, raw in rosbags_messages(reader, path, fmt, connections):
            yield LogMessage(connection.topic, connection.msgtype, timestamp_ns, raw, decoders[connection.id])
    finally:
        reader.close()


def _rosbags_decoder(reader: Any, msgtype: str, fmt: LogFormat) -> Callable[[bytes], Any]:

    def generic(raw: bytes) -> Any:
        return reader.deserialize(raw, msgtype)

    cdr = fmt is not LogFormat.ROSBAG1  # ROS 2 bags hold CDR
    return as_ros(msgtype, for_type(msgtype, generic) if cdr else generic)

"""Summarise ROS 1 ``.bag`` files and ROS 2 bags (folder or bare ``.db3``) with rosbags.

Per-topic time spans need the message timestamps, so the log is read once; raw message bytes
are dropped at once and nothing is deserialised, so memory stays flat.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from otas_logs.errors import InputLogError, one_line
from otas_logs.sources.detect import LogFormat
from otas_logs.sources.summary import LogSummary, TopicStats, TopicSummary

if TYPE_CHECKING:
    from rosbags.rosbag1 import Reader as Rosbag1Reader
    from rosbags.rosbag2 import Reader as Rosbag2Reader

__all__ = ["open_rosbags_reader", "scan_rosbags"]


def open_rosbags_reader(path: Path, fmt: LogFormat) -> Rosbag1Reader | Rosbag2Reader:
    """An opened rosbags reader for a ROS 1 bag or a ROS 2 bag; errors name the path."""
    try:
        if fmt is LogFormat.ROSBAG1:
            from rosbags.rosbag1 import Reader as Rosbag1Reader  # noqa: PLC0415

            reader: Rosbag1Reader | Rosbag2Reader = Rosbag1Reader(path)
        else:
            from rosbags.rosbag2 import Reader as Rosbag2Reader  # noqa: PLC0415

            reader = Rosbag2Reader(path)
        reader.open()
    except Exception as err:  # rosbags raises ReaderError and friends, sqlite errors, YAML errors
        raise InputLogError(f"{path}: cannot be read as {fmt.value} ({one_line(err)})") from err
    return reader


def scan_rosbags(path: Path, fmt: LogFormat) -> LogSummary:
    reader = open_rosbags_reader(path, fmt)
    try:
        per_topic: dict[str, TopicStats] = {c.topic: TopicStats() for c in reader.connections}
        types = {c.topic: c.msgtype for c in reader.connections}
        try:
            for connection, timestamp_ns, _raw in reader.messages():
                per_topic[connection.topic].add(timestamp_ns)
        except Exception as err:  # a damaged chunk or row surfaces only while reading
            raise InputLogError(f"{path}: corrupt {fmt.value} data ({one_line(err)})") from err
        storage = getattr(reader, "storage_plugin", None) or (
            "sqlite3" if fmt is LogFormat.ROSBAG2_SQLITE else None
        )
    finally:
        reader.close()
    topics = tuple(
        TopicSummary(
            name, types[name], s.count, s.first_ns, s.last_ns, "ros1" if fmt is LogFormat.ROSBAG1 else "cdr"
        )
        for name, s in sorted(per_topic.items())
    )
    firsts = [t.first_ns for t in topics if t.first_ns is not None]
    lasts = [t.last_ns for t in topics if t.last_ns is not None]
    return LogSummary(
        path=str(path),
        format=fmt.value,
        profile="ros1" if fmt is LogFormat.ROSBAG1 else "ros2",
        library=f"storage {storage}" if storage else None,
        indexed=True,
        message_count=sum(t.count for t in topics),
        start_ns=min(firsts) if firsts else None,
        end_ns=max(lasts) if lasts else None,
        topics=topics,
    )

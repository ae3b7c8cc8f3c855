"""Summarise ROS 1 ``.bag`` files and ROS 2 bags (folder or bare ``.db3``) with rosbags.

Per-topic time spans need the message timestamps, so the log is read once; raw message bytes
are dropped at once and nothing is deserialised, so memory stays flat.
"""

from __future__ import annotations

from pathlib import Path

from otas_logs.sources.detect import LogFormat
from otas_logs.sources.rosbags_io import open_rosbags_reader, rosbags_messages
from otas_logs.sources.summary import LogSummary, TopicStats, TopicSummary

__all__ = ["scan_rosbags"]


def scan_rosbags(path: Path, fmt: LogFormat) -> LogSummary:
    reader = open_rosbags_reader(path, fmt)
    try:
        per_topic: dict[str, TopicStats] = {c.topic: TopicStats() for c in reader.connections}
        types = {c.topic: c.msgtype for c in reader.connections}
        for connection, timestamp_ns, _raw in rosbags_messages(reader, path, fmt):
            per_topic[connection.topic].add(timestamp_ns)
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

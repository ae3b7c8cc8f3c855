"""Which point clouds of a log a run labels: those asked for, or every one that is not labelled
already; each one left out is said, with why."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from otas_logs.errors import UsageError
from otas_logs.sources.log_input import LogLike, as_log_input
from otas_logs.sources.messages import MessageStream
from otas_logs.sources.pointcloud import is_point_cloud_type
from otas_logs.sources.summary import TopicSummary

__all__ = ["LidarTopics", "resolve_lidar_topics"]


@dataclass(frozen=True)
class LidarTopics:
    topics: tuple[str, ...]  # the scans to label
    warnings: tuple[str, ...] = ()  # point clouds of the log that are not labelled, and why


def resolve_lidar_topics(
    log: LogLike, topics: Sequence[TopicSummary], asked: Sequence[str] | None
) -> LidarTopics:
    """The scan topics to label: ``asked`` (each must be a point cloud of the log), none for ``()``,
    or with ``None`` every point cloud but those that carry a ``label`` field already (ground
    truth, another tool's labels) and our own outputs."""
    clouds = [t.topic for t in topics if is_point_cloud_type(t.type) and t.count > 0]
    if asked is not None:
        for topic in asked:
            if topic not in clouds:
                listed = ", ".join(clouds) or "none"
                raise UsageError(
                    f"`lidar_topics` {topic}: not a point cloud topic of {log} (point clouds: {listed})"
                )
        return LidarTopics(
            tuple(asked),
            tuple(f"point cloud {t} not labelled: not asked for" for t in clouds if t not in asked),
        )
    chosen, warnings = [], []
    fields = _first_fields(log, [t for t in clouds if not t.startswith("/otas/")])
    for topic in clouds:
        if topic.startswith("/otas/"):
            continue
        if "label" in fields.get(topic, ()):
            warnings.append(
                f"point cloud {topic} not labelled: it has a 'label' field already "
                f"(`lidar_topics` {topic} labels it)"
            )
        else:
            chosen.append(topic)
    return LidarTopics(tuple(chosen), tuple(warnings))


def _first_fields(log: LogLike, topics: Sequence[str]) -> dict[str, tuple[str, ...]]:
    """Each topic's field names, from its first message (one pass, stopped when all are seen)."""
    out: dict[str, tuple[str, ...]] = {}
    if not topics:
        return out
    for message in MessageStream(as_log_input(log), topics):
        if message.topic not in out:
            out[message.topic] = tuple(str(f.name) for f in message.decoded().fields)
            if len(out) == len(topics):
                break
    return out

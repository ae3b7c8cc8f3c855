"""What ``otas-logs info`` reports about a log: topics, counts, rates and likely camera topics."""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from otas_logs.errors import SchemaError
from otas_logs.ros.typestore import normalize_type_name

__all__ = [
    "CAMERA_INFO_TYPES",
    "IMAGE_TYPES",
    "NOT_COLOUR_NAME",
    "POSE_TYPES",
    "Candidates",
    "LogSummary",
    "TopicStats",
    "TopicSummary",
    "find_candidates",
    "merge_summaries",
]

IMAGE_TYPES = frozenset({"sensor_msgs/Image", "sensor_msgs/CompressedImage", "foxglove_msgs/CompressedVideo"})
CAMERA_INFO_TYPES = frozenset({"sensor_msgs/CameraInfo"})
POSE_TYPES = frozenset(
    {
        "tf2_msgs/TFMessage",
        "nav_msgs/Odometry",
        "geometry_msgs/PoseStamped",
        "geometry_msgs/PoseWithCovarianceStamped",
        "geometry_msgs/TransformStamped",
    }
)
# image topics that carry something other than colour, by their names (frames.cameras uses it too)
NOT_COLOUR_NAME = re.compile(
    r"depth|disparity|semantic|label|mask|segment|class|instance|overlay|confidence|infra|/ir\b|thermal",
    re.IGNORECASE,
)
_DEPTH = re.compile(r"depth", re.IGNORECASE)


@dataclass
class TopicStats:
    """Running per-topic counts while scanning a log."""

    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None

    def add(self, log_time_ns: int) -> None:
        self.add_span(log_time_ns, log_time_ns, 1)

    def add_span(self, first_ns: int, last_ns: int, count: int) -> None:
        """Account for ``count`` messages logged between ``first_ns`` and ``last_ns``."""
        self.count += count
        self.first_ns = first_ns if self.first_ns is None else min(self.first_ns, first_ns)
        self.last_ns = last_ns if self.last_ns is None else max(self.last_ns, last_ns)


@dataclass(frozen=True)
class TopicSummary:
    """One topic of a log: its type, message count and log-time span.

    Attributes:
        topic: The topic name.
        type: The message type as stored in the log (``""`` for schemaless channels).
        count: How many messages it has.
        first_ns: Log time of its first message, in ns (None: no message).
        last_ns: Log time of its last message, in ns (None: no message).
        message_encoding: How its messages are serialised (``cdr``, ``ros1``, ...).
    """

    topic: str
    type: str  # as stored in the log ("" for schemaless channels)
    count: int
    first_ns: int | None
    last_ns: int | None
    message_encoding: str = "cdr"

    @property
    def rate_hz(self) -> float | None:
        """Mean rate from the first to the last message; None with fewer than two messages."""
        if self.count < 2 or self.first_ns is None or self.last_ns is None or self.last_ns <= self.first_ns:
            return None
        return (self.count - 1) * 1e9 / (self.last_ns - self.first_ns)


@dataclass(frozen=True)
class Candidates:
    """Topics that look like each input the pipeline needs, most likely first."""

    rgb: tuple[str, ...] = ()
    depth: tuple[str, ...] = ()
    camera_info: tuple[str, ...] = ()
    pose: tuple[str, ...] = ()


@dataclass(frozen=True)
class LogSummary:
    """What ``otas-logs info`` reports about a log (:func:`inspect_log`).

    Attributes:
        path: The log, as named (a split recording: its parts, ``a + b``).
        format: The container format, a :class:`LogFormat` value (``mcap``, ``rosbag1``, ...).
        profile: The MCAP profile, ``ros1`` or ``ros2`` for bags; None when the log names none.
        library: The MCAP writer library, or a rosbag2 bag's storage; None when unknown.
        indexed: Whether the counts come from the log's index (False: an MCAP read by streaming).
        message_count: How many messages the log has.
        start_ns: Log time of the first message, in ns (None: no message).
        end_ns: Log time of the last message, in ns (None: no message).
        topics: Every topic of the log.
        attachments: The names of the MCAP attachments.
        metadata: The names of the MCAP metadata records.
        warnings: What the scan found wrong (a missing index, a truncated file).
        parts: The files of a split recording (from :func:`inspect_log`: in time order); ``()`` for
            one file.
    """

    path: str
    format: str
    profile: str | None
    library: str | None
    indexed: bool
    message_count: int
    start_ns: int | None
    end_ns: int | None
    topics: tuple[TopicSummary, ...]
    attachments: tuple[str, ...] = ()
    metadata: tuple[str, ...] = ()
    warnings: tuple[str, ...] = field(default=())
    parts: tuple[str, ...] = ()  # the files of a split recording, in the order given; () for one file

    @property
    def candidates(self) -> Candidates:
        return find_candidates(self.topics)

    def to_json_dict(self) -> dict[str, object]:
        c = self.candidates
        return {
            "path": self.path,
            "format": self.format,
            "profile": self.profile,
            "library": self.library,
            "indexed": self.indexed,
            "message_count": self.message_count,
            "start_ns": self.start_ns,
            "end_ns": self.end_ns,
            "duration_s": None
            if self.start_ns is None or self.end_ns is None
            else (self.end_ns - self.start_ns) / 1e9,
            "topics": [
                {
                    "topic": t.topic,
                    "type": t.type,
                    "count": t.count,
                    "rate_hz": t.rate_hz,
                    "first_ns": t.first_ns,
                    "last_ns": t.last_ns,
                    "message_encoding": t.message_encoding,
                }
                for t in self.topics
            ],
            "candidates": {
                "rgb": list(c.rgb),
                "depth": list(c.depth),
                "camera_info": list(c.camera_info),
                "pose": list(c.pose),
            },
            "attachments": list(self.attachments),
            "metadata": list(self.metadata),
            "warnings": list(self.warnings),
            "parts": list(self.parts),
        }


def merge_summaries(name: str, parts: list[LogSummary]) -> LogSummary:
    """One summary of a recording split into ``parts``: counts add up, spans join; a topic with
    different types in two parts is an error (those parts are not one recording)."""
    topics: dict[str, tuple[TopicSummary, TopicStats]] = {}
    for part in parts:
        for t in part.topics:
            known = topics.get(t.topic)
            if known is None:
                known = topics[t.topic] = (t, TopicStats())
            elif normalize_type_name(known[0].type) != normalize_type_name(t.type):
                first = next(p.path for p in parts if any(x.topic == t.topic for x in p.topics))
                raise SchemaError(
                    f"{part.path}: topic {t.topic!r} is {t.type or '(no schema)'}, but "
                    f"{known[0].type or '(no schema)'} in {first}: these files are not parts of one log"
                )
            if t.count and t.first_ns is not None and t.last_ns is not None:
                known[1].add_span(t.first_ns, t.last_ns, t.count)
    merged = tuple(
        TopicSummary(name_, first.type, stats.count, stats.first_ns, stats.last_ns, first.message_encoding)
        for name_, (first, stats) in sorted(topics.items())
    )
    starts = [p.start_ns for p in parts if p.start_ns is not None]
    ends = [p.end_ns for p in parts if p.end_ns is not None]
    return LogSummary(
        path=name,
        format=parts[0].format,
        profile=parts[0].profile,
        library=parts[0].library,
        indexed=all(p.indexed for p in parts),
        message_count=sum(p.message_count for p in parts),
        start_ns=min(starts) if starts else None,
        end_ns=max(ends) if ends else None,
        topics=merged,
        attachments=tuple(dict.fromkeys(a for p in parts for a in p.attachments)),
        metadata=tuple(dict.fromkeys(m for p in parts for m in p.metadata)),
        warnings=tuple(w for p in parts for w in p.warnings),
        parts=tuple(p.path for p in parts),
    )


def find_candidates(topics: tuple[TopicSummary, ...]) -> Candidates:
    """Guess the colour, depth, camera info and pose topics from types and names."""
    # /otas/ topics are annotations written by otas-logs, never camera inputs
    images = [
        t.topic
        for t in topics
        if normalize_type_name(t.type) in IMAGE_TYPES and not t.topic.startswith("/otas/")
    ]
    depth = [name for name in images if _DEPTH.search(name)]
    rgb = [name for name in images if not NOT_COLOUR_NAME.search(name)]
    infos = [t.topic for t in topics if normalize_type_name(t.type) in CAMERA_INFO_TYPES]
    poses = [t.topic for t in topics if normalize_type_name(t.type) in POSE_TYPES and t.topic != "/tf_static"]
    return Candidates(
        rgb=tuple(
            sorted(rgb, key=lambda n: (not re.search("color|colour|rgb", n, re.I), "compressed" in n, n))
        ),
        depth=tuple(sorted(depth, key=lambda n: ("aligned" not in n and "registered" not in n, n))),
        camera_info=tuple(sorted(infos, key=lambda n: (bool(_DEPTH.search(n)), n))),
        pose=tuple(sorted(poses, key=lambda n: (n != "/tf", n))),
    )

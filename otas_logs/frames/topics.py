"""Choosing the colour, depth, camera-info and pose topics of a log, or checking the user's choice."""

from __future__ import annotations

import posixpath
from dataclasses import dataclass
from pathlib import Path

from otas_logs.errors import InputLogError, UsageError
from otas_logs.frames.options import ReaderOptions
from otas_logs.frames.records import SourceTopics
from otas_logs.ros.typestore import normalize_type_name
from otas_logs.sources.summary import IMAGE_TYPES, POSE_TYPES, TopicSummary, find_candidates

__all__ = ["ResolvedTopics", "resolve_topics"]


@dataclass(frozen=True)
class ResolvedTopics:
    rgb: str
    rgb_type: str
    depth: str | None
    depth_type: str | None
    camera_info: str
    depth_camera_info: str | None  # for depth that is not registered to the colour camera
    pose: str | None
    pose_type: str | None
    tf: tuple[str, ...]
    rgb_rate_hz: float | None
    start_ns: int | None

    @property
    def sources(self) -> SourceTopics:
        """The topics a frame records it came from."""
        return SourceTopics(self.rgb, self.depth, self.camera_info, self.pose)

    @property
    def all(self) -> tuple[str, ...]:
        names = [self.rgb, self.depth, self.camera_info, self.depth_camera_info, self.pose, *self.tf]
        return tuple(dict.fromkeys(n for n in names if n))


def _namespace(topic: str) -> str:
    return posixpath.dirname(topic.removesuffix("/compressed").removesuffix("/compressedDepth"))


def _info_for(image_topic: str, infos: list[str]) -> str | None:
    """The camera info whose namespace is the longest prefix of the image topic's."""
    ns = _namespace(image_topic)
    matches = [i for i in infos if ns == _namespace(i) or ns.startswith(_namespace(i) + "/")]
    return max(matches, key=lambda i: len(_namespace(i)), default=None)


def _require(
    path: str | Path, topics: dict[str, TopicSummary], name: str | None, flag: str, kinds: frozenset[str]
) -> str | None:
    if name is None or name == "":
        return name
    if name not in topics:
        available = ", ".join(sorted(topics)) or "none"
        raise UsageError(f"{path}: {flag} {name!r} is not in the log (topics: {available})")
    type_name = normalize_type_name(topics[name].type)
    if kinds and type_name not in kinds:
        raise UsageError(
            f"{path}: {flag} {name!r} has type {topics[name].type!r}, expected one of {sorted(kinds)}"
        )
    return name


def _one(path: str | Path, role: str, flag: str, names: list[str]) -> str:
    if len(names) == 1:
        return names[0]
    if not names:
        raise InputLogError(f"{path}: no {role} topic found; name it with {flag}")
    raise UsageError(f"{path}: several {role} topics ({', '.join(names)}); choose one with {flag}")


def _pick_rgb(path: str | Path, summary: tuple[TopicSummary, ...]) -> str:
    candidates = list(find_candidates(summary).rgb)
    # X and X/compressed are one camera: prefer the raw stream
    deduped = [
        c
        for c in candidates
        if not (c.endswith("/compressed") and c.removesuffix("/compressed") in candidates)
    ]
    return _one(path, "colour image", "--rgb", deduped)


def _pick_depth(path: str | Path, summary: tuple[TopicSummary, ...], rgb: str) -> str | None:
    candidates = list(find_candidates(summary).depth)
    root = rgb.strip("/").split("/")[0]
    same_camera = [c for c in candidates if c.strip("/").split("/")[0] == root] or candidates
    aligned = [c for c in same_camera if "aligned" in c or "registered" in c]
    pool = aligned or same_camera
    # X and X/compressedDepth are one camera: prefer the raw stream
    compressed = ("/compressedDepth", "/compressed")
    deduped = [c for c in pool if not (c.endswith(compressed) and c.rsplit("/", 1)[0] in pool)]
    return None if not deduped else _one(path, "depth image", "--depth", deduped)


def resolve_topics(
    path: str | Path, summary: tuple[TopicSummary, ...], options: ReaderOptions, start_ns: int | None
) -> ResolvedTopics:
    by_name = {t.topic: t for t in summary}
    infos = [t.topic for t in summary if normalize_type_name(t.type) == "sensor_msgs/CameraInfo"]
    rgb = _require(path, by_name, options.rgb_topic, "--rgb", IMAGE_TYPES) or _pick_rgb(path, summary)
    if options.depth_topic is None:
        depth = _pick_depth(path, summary, rgb)
    else:
        depth = _require(path, by_name, options.depth_topic, "--depth", IMAGE_TYPES) or None
    info = _require(
        path, by_name, options.camera_info_topic, "--camera-info", frozenset({"sensor_msgs/CameraInfo"})
    )
    info = info or _info_for(rgb, infos)
    if info is None:
        listed = ", ".join(infos) or "none"
        raise InputLogError(
            f"{path}: no camera info for {rgb!r} (camera info topics: {listed}); use --camera-info"
        )
    depth_info = _info_for(depth, infos) if depth else None
    pose = _require(path, by_name, options.pose_topic, "--pose-topic", POSE_TYPES - {"tf2_msgs/TFMessage"})
    tf = tuple(t for t in ("/tf", "/tf_static") if t in by_name)
    rate = by_name[rgb].rate_hz
    return ResolvedTopics(
        rgb=rgb,
        rgb_type=normalize_type_name(by_name[rgb].type),
        depth=depth,
        depth_type=normalize_type_name(by_name[depth].type) if depth else None,
        camera_info=info,
        depth_camera_info=depth_info if depth_info != info else None,
        pose=pose,
        pose_type=normalize_type_name(by_name[pose].type) if pose else None,
        tf=tf,
        rgb_rate_hz=rate,
        start_ns=start_ns,
    )

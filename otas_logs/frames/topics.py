"""Choosing the colour, depth, camera-info and pose topics of a log, or checking the user's choice."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path

from otas_logs.errors import InputLogError, UsageError
from otas_logs.frames.cameras import Camera, CameraLayout, find_cameras, info_for, namespace
from otas_logs.frames.clocks import choose_clock
from otas_logs.frames.options import ReaderOptions
from otas_logs.frames.records import SourceTopics
from otas_logs.ros.typestore import normalize_type_name
from otas_logs.sources.image_probe import ImageProbe
from otas_logs.sources.summary import CAMERA_INFO_TYPES, IMAGE_TYPES, POSE_TYPES, TopicSummary

__all__ = ["ResolvedTopics", "resolve_cameras", "resolve_topics"]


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
    camera: str = ""  # the camera's namespace (frames.cameras)
    clock: str = "header"  # what frames are synchronised on: "header" stamps or "log" time
    warnings: tuple[str, ...] = ()  # streams and cameras of the log that are not read

    @property
    def sources(self) -> SourceTopics:
        """The topics a frame records it came from."""
        return SourceTopics(self.rgb, self.depth, self.camera_info, self.pose)

    @property
    def all(self) -> tuple[str, ...]:
        names = [self.rgb, self.depth, self.camera_info, self.depth_camera_info, self.pose, *self.tf]
        return tuple(dict.fromkeys(n for n in names if n))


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


def _choose(path: str | Path, layout: CameraLayout, rgb: str | None, infos: list[str]) -> Camera | None:
    """The camera to read: the one ``--rgb`` names, else the only one (with depth, if any has)."""
    if rgb is not None:
        return layout.camera_of(rgb)
    cameras = layout.cameras
    with_depth = [c for c in cameras if c.depth]
    pool = with_depth or list(cameras)
    if len(pool) == 1:
        return pool[0]
    if pool:
        listed = "; ".join(f"{c.name}: {c.rgb}" + (f" + {c.depth}" if c.depth else "") for c in pool)
        raise UsageError(
            f"{path}: several cameras ({listed}); choose one with `camera` NAME (or `rgb_topic` TOPIC), "
            "or read every one with `camera='all'`"
        )
    colour = [s.topic for s in layout.streams if s.kind == "colour" and info_for(s.topic, infos) is None]
    if colour:
        raise _no_camera_info(path, colour[0], infos)
    images = ", ".join(f"{s.topic} ({s.kind}: {s.why})" for s in layout.streams)
    found = f" (image topics: {images})" if images else ""
    raise InputLogError(f"{path}: no colour image topic found{found}; name it with `rgb_topic`")


def _no_camera_info(path: str | Path, rgb: str, infos: list[str]) -> InputLogError:
    listed = ", ".join(infos) or "none"
    return InputLogError(
        f"{path}: no camera info for {rgb!r} (camera info topics: {listed}); use `camera_info_topic`"
    )


def _unused_warnings(layout: CameraLayout, used: set[str], read: set[str], *, want_depth: bool) -> list[str]:
    """One line for each colour or depth stream, and each camera, that the read leaves out
    (depth streams not when --depth '' asked for none); ``used``: the topics read, ``read``: the
    colour topics of the cameras read."""
    lines = [
        f"camera {c.name} ({c.rgb}) is not read: `rgb_topic` {c.rgb} reads it"
        for c in layout.cameras
        if c.rgb not in read
    ]
    kinds = {s.topic: s.kind for s in layout.streams}
    said = ("colour", "depth") if want_depth else ("colour",)
    for topic, why in layout.unused:
        if kinds.get(topic) in said and topic not in used:
            lines.append(f"{topic} is not read: {why}")
    return lines


@dataclass(frozen=True)
class _Log:
    """What topic resolution needs of a log, found once for every camera."""

    path: str | Path
    by_name: dict[str, TopicSummary]
    infos: list[str]
    probes: Mapping[str, ImageProbe]
    start_ns: int | None
    tf: tuple[str, ...]

    @classmethod
    def of(
        cls, path: str | Path, summary: tuple[TopicSummary, ...], start_ns: int | None,
        probes: Mapping[str, ImageProbe] | None,
    ) -> _Log:  # fmt: skip
        by_name = {t.topic: t for t in summary}
        infos = [t.topic for t in summary if normalize_type_name(t.type) in CAMERA_INFO_TYPES]
        # ROS's two TF topics, and any topic of Foxglove transforms (the SDK names them freely)
        foxglove_tf = sorted(t.topic for t in summary if t.type.startswith("foxglove.FrameTransform"))
        tf = tuple(dict.fromkeys([*(t for t in ("/tf", "/tf_static") if t in by_name), *foxglove_tf]))
        return cls(path, by_name, infos, probes or {}, start_ns, tf)


def resolve_topics(
    path: str | Path,
    summary: tuple[TopicSummary, ...],
    options: ReaderOptions,
    start_ns: int | None,
    probes: Mapping[str, ImageProbe] | None = None,
) -> ResolvedTopics:
    """The topics to read for one camera; ``probes`` (each image topic's first message) tell
    colour from depth. See :func:`resolve_cameras` for ``--camera``."""
    log = _Log.of(path, summary, start_ns, probes)
    rgb_given = _require(path, log.by_name, options.rgb_topic, "`rgb_topic`", IMAGE_TYPES)
    depth_given = _require(path, log.by_name, options.depth_topic, "`depth_topic`", IMAGE_TYPES)
    info_given = _require(
        path, log.by_name, options.camera_info_topic, "`camera_info_topic`", CAMERA_INFO_TYPES
    )
    layout = find_cameras(summary, log.probes, rgb=rgb_given, depth=depth_given or None)
    camera = _choose(path, layout, rgb_given, log.infos)
    if camera is None:  # --rgb names a stream with no camera info of its own
        assert rgb_given is not None
        if info_given is None:
            raise _no_camera_info(path, rgb_given, log.infos)
        camera = Camera(namespace(rgb_given), rgb_given, info_given, None, None, None, ())
    depth = camera.depth if options.depth_topic is None else (depth_given or None)
    topics = _resolved(log, options, camera, depth, info_given or camera.camera_info)
    used = {camera.rgb, *([depth] if depth else [])}
    warnings = _unused_warnings(layout, used, {camera.rgb}, want_depth=options.depth_topic != "")
    return replace(topics, warnings=(*warnings, *topics.warnings))


def resolve_cameras(
    path: str | Path,
    summary: tuple[TopicSummary, ...],
    options: ReaderOptions,
    start_ns: int | None,
    probes: Mapping[str, ImageProbe] | None = None,
) -> tuple[ResolvedTopics, ...]:
    """The cameras a read covers: ``--camera all`` every camera of the log (each with its own
    colour, depth and camera info; TF and the pose topic shared), ``--camera NAME`` the one
    ``info`` names so, several ``--rgb`` the cameras of those colour streams, else the one
    :func:`resolve_topics` picks."""
    if options.camera is None and not options.rgb_topics:
        return (resolve_topics(path, summary, options, start_ns, probes),)
    log = _Log.of(path, summary, start_ns, probes)
    found = layout = find_cameras(summary, log.probes)
    if options.rgb_topics:
        layout = _named_cameras(path, log, layout, options.rgb_topics)
    if options.camera not in (None, "all"):
        named = next((c for c in layout.cameras if c.name == options.camera), None)
        if named is None:
            listed = ", ".join(c.name for c in layout.cameras) or "none"
            raise UsageError(
                f"{path}: `camera` {options.camera!r} is not a camera of the log (cameras: {listed})"
            )
        chosen = replace(options, camera=None, rgb_topic=named.rgb)
        return (resolve_topics(path, summary, chosen, start_ns, probes),)
    if not layout.cameras:
        _choose(path, layout, None, log.infos)  # raises: says why there is no camera
    want_depth = options.depth_topic != ""
    cameras = tuple(
        _resolved(log, options, c, c.depth if want_depth else None, c.camera_info) for c in layout.cameras
    )
    _one_pose_per_camera(path, options, cameras)
    used = {t for c in cameras for t in (c.rgb, c.depth) if t}
    # from every camera found: one that no --rgb names is said, not dropped
    warnings = _unused_warnings(found, used, {c.rgb for c in cameras}, want_depth=want_depth)
    first = replace(cameras[0], warnings=(*warnings, *cameras[0].warnings))
    return (first, *cameras[1:])


def _named_cameras(path: str | Path, log: _Log, layout: CameraLayout, rgb: tuple[str, ...]) -> CameraLayout:
    """The layout less the cameras no ``--rgb`` names; a topic that is no camera's colour is an error."""
    for topic in rgb:
        _require(path, log.by_name, topic, "`rgb_topic`", IMAGE_TYPES)
    if len(set(rgb)) != len(rgb):
        raise UsageError(f"{path}: `rgb_topic` names one topic twice ({', '.join(rgb)})")
    by_rgb = {c.rgb: c for c in layout.cameras}
    for topic in rgb:
        if topic not in by_rgb:
            listed = ", ".join(f"{c.name}: {c.rgb}" for c in layout.cameras) or "none"
            raise UsageError(
                f"{path}: `rgb_topic` {topic!r} is not the colour stream of a camera (cameras: {listed}); "
                "one `rgb_topic` alone reads any colour stream"
            )
    return replace(layout, cameras=tuple(c for c in layout.cameras if c.rgb in rgb))


def _one_pose_per_camera(
    path: str | Path, options: ReaderOptions, cameras: tuple[ResolvedTopics, ...]
) -> None:
    """Several cameras each need their own pose: one frame or one PoseStamped for all would put
    every camera where the first one is."""
    if len(cameras) < 2:
        return
    if options.camera_frame:
        raise UsageError(
            f"{path}: `camera_frame` names one camera's frame; `camera='all'` reads {len(cameras)}"
        )
    stamped = ("geometry_msgs/PoseStamped", "geometry_msgs/PoseWithCovarianceStamped")
    if cameras[0].pose_type in stamped and options.pose_child_frame is None:
        raise UsageError(
            f"{path}: `pose_topic` {cameras[0].pose} names no child frame, so it would be every camera's "
            "pose: give `pose_child_frame` (e.g. base_link) with `camera='all'`"
        )


def _resolved(
    log: _Log, options: ReaderOptions, camera: Camera, depth: str | None, info: str
) -> ResolvedTopics:
    """One camera's topics: its colour, depth and camera info, the pose and TF topics, the clock."""
    by_name = log.by_name
    depth_info = info_for(depth, log.infos) if depth else None
    pose = _require(
        log.path, by_name, options.pose_topic, "`pose_topic`", POSE_TYPES - {"tf2_msgs/TFMessage"}
    )
    probe = log.probes.get(camera.rgb)
    clock, clock_note = choose_clock(options.clock, camera.rgb, probe.stamps_ns if probe else ())
    return ResolvedTopics(
        rgb=camera.rgb,
        rgb_type=normalize_type_name(by_name[camera.rgb].type),
        depth=depth,
        depth_type=normalize_type_name(by_name[depth].type) if depth else None,
        camera_info=info,
        depth_camera_info=depth_info if depth_info != info else None,
        pose=pose,
        pose_type=normalize_type_name(by_name[pose].type) if pose else None,
        tf=log.tf,
        rgb_rate_hz=by_name[camera.rgb].rate_hz,
        start_ns=log.start_ns,
        camera=camera.name,
        clock=clock,
        warnings=(clock_note,) if clock_note else (),
    )

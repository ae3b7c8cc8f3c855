"""Reader options shared by every command that reads frames from a log."""

from __future__ import annotations

import math
from dataclasses import dataclass

from otas_logs.errors import UsageError
from otas_logs.frames.clocks import check_clock

__all__ = ["ReaderOptions"]


@dataclass(frozen=True)
class ReaderOptions:
    """What to read from a log and how frames are assembled; topics left None are auto-detected.

    The values are checked when the options are made: a conflicting or invalid one is a
    :class:`~otas_logs.errors.UsageError` naming the field.

    Attributes:
        camera: None: the one camera picked; ``"all"``: every camera, read together; or a camera's
            name (``info`` prints them). Not with ``rgb_topic``, ``depth_topic`` or
            ``camera_info_topic``.
        rgb_topic: The colour image topic.
        rgb_topics: Several colour topics: the cameras of those streams, read together, each with
            its own depth and camera info.
        depth_topic: The depth image topic; None: auto-detect; ``""``: read no depth.
        camera_info_topic: The colour camera's ``CameraInfo`` topic.
        pose_topic: A pose topic (odometry, pose or transform messages); None: poses from ``/tf``.
        pose_child_frame: The frame a ``PoseStamped`` topic's poses are of, since its messages name
            no child frame; None: the camera frame.
        world_frame: The frame poses are given in; None: the root of the camera frame's TF tree.
        camera_frame: The colour camera's optical frame, instead of its images' ``frame_id``.
        with_pose: Look up each frame's pose (a frame without one is skipped); False: no poses.
        slop_ms: The most a depth image's stamp may differ from its colour image's, in ms; None:
            from the colour rate (half its period, at most 50 ms).
        max_depth_m: Depth beyond it is invalid (NaN), in metres; None: no limit.
        undistort: Undistort the colour (and depth) images with the camera info's distortion.
        clock: ``"header"``, ``"log"`` or ``"auto"``: what frames are synchronised on
            (:mod:`otas_logs.frames.clocks`).
        start_s: Log time to start at: seconds from the log start, or absolute when above 1e9;
            None: the log start.
        end_s: Log time to stop before, as ``start_s``; None: the log end.
        stride: Keep one in every ``stride`` frames that could be assembled.
        max_frames: Stop after this many frames of each camera; None: no limit.
        min_translation_m: Keyframes (with poses): keep a frame only when the camera moved this
            far, in metres, or turned ``min_rotation_deg`` since the last one kept; 0: no such gate.
        min_rotation_deg: Keyframes: the turn, in degrees, that also keeps a frame; 0: no such gate.
        tf_tolerance_ms: How far before or after a TF edge's samples its nearest sample is used,
            in ms (transforms are never extrapolated).
        wait_s: How far (log time) to look ahead for a frame's depth, info and pose, in seconds.
        queue_size: How many frames are decoded ahead of the consumer.
        max_pending: Colour images waiting for their partners at most; None: twice the wait window
            at the colour rate, 16..256. Bounds memory when log times never advance.
    """

    camera: str | None = None  # None: the one camera picked; "all"; or a camera's name (info prints them)
    rgb_topic: str | None = None
    rgb_topics: tuple[str, ...] = ()  # several --rgb: the cameras of those colour streams, read together
    depth_topic: str | None = None  # None: auto-detect; "" : read no depth
    camera_info_topic: str | None = None
    pose_topic: str | None = None  # None: poses from /tf
    pose_child_frame: str | None = None  # for PoseStamped topics, whose messages name no child frame
    world_frame: str | None = None
    camera_frame: str | None = None  # the colour camera's optical frame, instead of its images' frame_id
    with_pose: bool = True
    slop_ms: float | None = None  # None: from the colour rate
    max_depth_m: float | None = None
    undistort: bool = False
    clock: str = "auto"  # "header", "log" or "auto": what frames are synchronised on (frames.clocks)
    start_s: float | None = None  # log time: seconds from the log start, or absolute when above 1e9
    end_s: float | None = None
    stride: int = 1
    max_frames: int | None = None
    min_translation_m: float = 0.0
    min_rotation_deg: float = 0.0
    tf_tolerance_ms: float = 0.0
    wait_s: float = 2.0  # how far (log time) to look ahead for a frame's depth, info and pose
    queue_size: int = 8
    # colour images waiting for their partners at most; None: twice the wait window at the colour
    # rate, 16..256. Bounds memory when log times never advance (the wait never ends).
    max_pending: int | None = None

    def selection_ns(self, log_start_ns: int) -> tuple[int | None, int | None]:
        """``start_s`` and ``end_s`` in log time (None: an open end): seconds from the log's start,
        or absolute seconds when above 1e9."""
        return _log_time(self.start_s, log_start_ns), _log_time(self.end_s, log_start_ns)

    def __post_init__(self) -> None:
        if self.camera is not None and (self.rgb_topic or self.depth_topic or self.camera_info_topic):
            raise UsageError(
                f"`camera` {self.camera} names the camera whose own topics are read: without `rgb_topic`, "
                "`depth_topic` and `camera_info_topic`"
            )
        if self.rgb_topics and (
            self.camera is not None or self.rgb_topic or self.depth_topic or self.camera_info_topic
        ):
            raise UsageError(
                f"`rgb_topics` given {len(self.rgb_topics)} times reads those cameras, each with its own "
                "depth and camera info: without `camera`, `depth_topic` and `camera_info_topic`"
            )
        check_clock(self.clock)
        if self.stride < 1:
            raise UsageError(f"`stride` {self.stride}: must be at least 1")
        if self.max_frames is not None and self.max_frames < 1:
            raise UsageError(f"`max_frames` {self.max_frames}: must be at least 1")
        if self.max_pending is not None and self.max_pending < 1:
            raise UsageError(f"`max_pending` {self.max_pending}: must be at least 1")
        for name in ("slop_ms", "max_depth_m", "min_translation_m", "min_rotation_deg", "tf_tolerance_ms"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value >= 0):
                raise UsageError(f"`{name}` {value}: must be a finite number, not negative")
        if self.max_depth_m == 0:  # every depth pixel would be invalid
            raise UsageError("`max_depth_m` 0: must be positive")
        for name in ("start_s", "end_s", "wait_s"):
            value = getattr(self, name)
            if value is not None and not math.isfinite(value):
                raise UsageError(f"`{name}` {value}: must be a finite number")
        if self.start_s is not None and self.end_s is not None and self.end_s <= self.start_s:
            raise UsageError(f"`end_s` {self.end_s} must be after `start_s` {self.start_s}")


def _log_time(seconds: float | None, log_start_ns: int) -> int | None:
    if seconds is None:
        return None
    return round(seconds * 1e9) if seconds > 1e9 else log_start_ns + round(seconds * 1e9)

"""Reader options shared by every command that reads frames from a log."""

from __future__ import annotations

import math
from dataclasses import dataclass

from otas_logs.errors import UsageError
from otas_logs.frames.clocks import check_clock

__all__ = ["ReaderOptions"]


@dataclass(frozen=True)
class ReaderOptions:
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

"""The records frame assembly produces: synchronised frames, batches and a report of what was skipped."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from otas_logs.geometry.camera import CameraIntrinsics

__all__ = ["Frame", "ReadReport", "SourceTopics"]


@dataclass(frozen=True)
class SourceTopics:
    rgb: str
    depth: str | None
    camera_info: str
    pose: str | None  # None: poses come from /tf; "" when no pose was asked for


@dataclass(frozen=True)
class Frame:
    """One synchronised RGB-D frame. ``stamp_ns`` is the colour image's header stamp."""

    index: int
    stamp_ns: int
    rgb: np.ndarray  # (H, W, 3) uint8
    depth_m: np.ndarray | None  # (H, W) float32, NaN where invalid; None without a depth topic
    intrinsics: CameraIntrinsics
    world_from_camera: np.ndarray | None  # (4, 4) float64, camera = optical frame
    frame_id: str
    world_frame: str | None
    depth_stamp_ns: int | None
    info_stamp_ns: int
    topics: SourceTopics
    rgb_log_time_ns: int = 0  # when the colour message was logged (annotations reuse it)
    camera: str = ""  # the camera's name (its namespace, as `info` prints it); frames.cameras

    @property
    def valid_depth_fraction(self) -> float:
        return 0.0 if self.depth_m is None else float(np.isfinite(self.depth_m).mean())


@dataclass
class ReadReport:
    """What the reader used and what it skipped, with reasons and counts.

    ``skipped`` counts colour frames that were not emitted; ``notes`` counts everything else the
    reader set aside or did out of order (unusable transforms, buffers over their bound), each
    phrased as a count's noun, e.g. "transforms ignored on /tf: NaN, inf or a zero quaternion".
    """

    topics: SourceTopics | None = None
    frames: int = 0
    skipped: Counter[str] = field(default_factory=Counter)
    notes: Counter[str] = field(default_factory=Counter)
    warnings: list[str] = field(default_factory=list)

    def skip(self, reason: str) -> None:
        self.skipped[reason] += 1

    def note(self, what: str, count: int = 1) -> None:
        self.notes[what] += count

    def describe(self) -> str:
        parts = [f"{self.frames} frames"]
        parts += [f"{count} skipped: {reason}" for reason, count in sorted(self.skipped.items())]
        parts += [f"{count} {what}" for what, count in sorted(self.notes.items())]
        return "; ".join(parts)

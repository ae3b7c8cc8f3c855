"""LiDAR scans labelled from the camera frames of the same run, as the frames are segmented.

The model loop hands each segmented frame to a :class:`ScanLabeller`; it reads scans (a
``ScanReader`` iterator) only as far as the frames have come, and labels a scan once every camera
has a frame past its stamp by the gap (or the run ends): then each camera's frame nearest the scan
in time, within ``max_gap_ms``, is a view (``stages.point_labels``). Each point is carried to the
camera's time through the world frame (the scan's deskewed world points, the frame's pose), so a
scan and a frame apart in time still meet where the robot was. Scans with no camera frame within
the gap are counted, not labelled.
"""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from otas_logs.errors import InputLogError
from otas_logs.frames.lidar_topics import LidarTopics
from otas_logs.frames.reader import FrameReader
from otas_logs.frames.records import Frame
from otas_logs.frames.scans import PoseSource, Scan, ScanReader, read_ahead
from otas_logs.jobs.map_labels import VoxelLabels
from otas_logs.sinks.labelled_scans import labelled_topic
from otas_logs.sources.log_input import LogLike
from otas_logs.stages.pipeline import FrameSegmentation
from otas_logs.stages.point_labels import (
    CameraView,
    LabelledScan,
    PointLabelOptions,
    label_points,
)

__all__ = [
    "ScanLabelReport",
    "ScanLabeller",
    "ScanLabelling",
    "camera_view",
    "lidar_provenance",
    "pose_source",
]


MAX_PENDING_SCANS = 32  # scans waiting for a camera to pass them, at most


@dataclass
class ScanLabelReport:
    labelled: Counter[str] = field(default_factory=Counter)  # scans, per topic
    points: int = 0
    points_seen: int = 0
    points_labelled: int = 0
    skipped: Counter[str] = field(default_factory=Counter)
    seen_by: str = "seen by a camera"  # from a map: "in a voxel of the map"

    def describe(self) -> str:
        if not self.labelled and not self.skipped:
            return "no LiDAR scan"
        scans = ", ".join(f"{n} on {t}" for t, n in sorted(self.labelled.items())) or "none"
        share = 100.0 * self.points_seen / self.points if self.points else 0.0
        named = 100.0 * self.points_labelled / self.points if self.points else 0.0
        parts = [
            f"scans labelled: {scans}; {self.points} points, {share:.1f}% {self.seen_by}, "
            f"{named:.1f}% given a class"
        ]
        parts += [f"{n} scans skipped: {why}" for why, n in sorted(self.skipped.items())]
        return "; ".join(parts)


def pose_source(reader: FrameReader) -> PoseSource | None:
    """The frames' pose topic (``--pose-topic``), for the scans to be placed with the same poses."""
    t = reader.topics
    if not t.pose or t.pose_type is None:
        return None
    return PoseSource(t.pose, t.pose_type, reader.options.pose_child_frame)


def lidar_provenance(
    lidar: LidarTopics, options: PointLabelOptions, voxels: VoxelLabels | None = None
) -> dict[str, Any]:
    """What the outputs record of the scans labelled (nothing when none was)."""
    if not lidar.topics:
        return {}
    source = (
        {"labels_from": "map", "map": voxels.source}
        if voxels is not None
        else {"labels_from": "cameras", "fusion": "highest score of the views that see a point"}
    )
    return {
        "lidar": {
            "topics": {t: labelled_topic(t) for t in lidar.topics},
            **source,
            "options": asdict(options),
        }
    }


def camera_view(frame: Frame, seg: FrameSegmentation) -> CameraView:
    """A segmented frame as a view: its labels, the best class's similarity per pixel, its depth."""
    if frame.world_from_camera is None:
        raise InputLogError(f"camera {frame.camera or frame.frame_id}: LiDAR labels need the camera's pose")
    h, w = seg.labels.shape
    if seg.similarity_full is not None:
        confidence = seg.similarity_full.max(axis=0)
    else:  # the cells' scores, nearest to each pixel
        d = seg.similarity.shape[-1]
        rows, cols = (np.arange(h) * d) // h, (np.arange(w) * d) // w
        confidence = seg.similarity.max(axis=0)[rows[:, None], cols[None, :]]
    depth = frame.depth_m if frame.depth_m is not None and frame.depth_m.shape == (h, w) else None
    return CameraView(
        frame.camera,
        frame.stamp_ns,
        seg.labels,
        confidence.astype(np.float32),
        frame.intrinsics,
        frame.world_from_camera,
        depth,
        frame.world_frame,
    )


class ScanLabeller:
    """Feed segmented frames in read order with :meth:`add`; labelled scans come out in stamp order."""

    def __init__(
        self,
        scans: Iterator[Scan],
        cameras: Sequence[str],
        options: PointLabelOptions | None = None,
        voxels: VoxelLabels | None = None,
    ):
        """``voxels``: label from a map of the log instead of the frames (the scans are paired
        with frames as ever, so the same scans are labelled)."""
        self.options = options or PointLabelOptions()
        self.voxels = voxels
        self.report = ScanLabelReport(seen_by="in a voxel of the map" if voxels else "seen by a camera")
        self.gap_ns = round(self.options.max_gap_ms * 1e6)
        self._scans = scans
        self._next: Scan | None = None
        self._exhausted = False
        self._views: dict[str, deque[CameraView]] = {c: deque() for c in cameras}
        self._pending: deque[Scan] = deque()
        self._pulled_until: int | None = None  # every scan stamped up to here has been read

    def add(self, frame: Frame, seg: FrameSegmentation) -> list[LabelledScan]:
        views = self._views.setdefault(frame.camera, deque())
        views.append(camera_view(frame, seg))
        self._pull(until_ns=frame.stamp_ns + self.gap_ns)
        # every camera past a scan's window: no nearer frame of any can still come
        horizon = min((v[-1].stamp_ns for v in self._views.values() if v), default=None)
        out: list[LabelledScan] = []
        while self._pending and horizon is not None and self._pending[0].stamp_ns + self.gap_ns <= horizon:
            out.extend(self._label(self._pending.popleft()))
        # a camera that stopped giving frames holds the horizon back: memory stays bounded
        while len(self._pending) > MAX_PENDING_SCANS:
            out.extend(self._label(self._pending.popleft()))
        self._prune()
        return out

    def finish(self) -> list[LabelledScan]:
        """The scans still waiting, labelled from the frames there are; later scans are not read."""
        last = max((v[-1].stamp_ns for v in self._views.values() if v), default=None)
        if last is not None:
            self._pull(until_ns=last + self.gap_ns)
        out: list[LabelledScan] = []
        while self._pending:
            out.extend(self._label(self._pending.popleft()))
        return out

    def _pull(self, until_ns: int) -> None:
        self._pulled_until = max(until_ns, self._pulled_until or until_ns)
        while not self._exhausted:
            if self._next is None:
                self._next = next(self._scans, None)
                if self._next is None:
                    self._exhausted = True
                    return
            if self._next.stamp_ns > until_ns:
                return
            self._pending.append(self._next)
            self._next = None

    def _label(self, scan: Scan) -> Iterator[LabelledScan]:
        chosen = []
        for views in self._views.values():
            near = [v for v in views if abs(v.stamp_ns - scan.stamp_ns) <= self.gap_ns]
            if near:
                chosen.append(min(near, key=lambda v: abs(v.stamp_ns - scan.stamp_ns)))
        if not chosen:
            self.report.skipped[f"{scan.topic}: no camera frame within {self.options.max_gap_ms:g} ms"] += 1
            return
        for view in chosen:
            if view.world_frame is not None and view.world_frame.lstrip("/") != scan.world_frame.lstrip("/"):
                raise InputLogError(
                    f"{scan.topic}: the scans are placed in {scan.world_frame!r}, the camera "
                    f"{view.camera or 'frames'} in {view.world_frame!r}: no TF path joins them "
                    "(`world_frame` names one frame for both)"
                )
        if self.voxels is not None:
            labels = self.voxels.label(scan)
        else:
            labels = label_points(scan.points_world_m, chosen, self.options)
        self.report.labelled[scan.topic] += 1
        self.report.points += len(labels.label)
        self.report.points_seen += labels.seen
        self.report.points_labelled += labels.labelled
        yield LabelledScan(scan, labels, tuple((v.camera, v.stamp_ns) for v in chosen))

    def _prune(self) -> None:
        """Views older than the oldest scan still to label (less its gap) are never needed again;
        each camera keeps its newest, which says how far it has come."""
        oldest = self._pending[0].stamp_ns if self._pending else self._pulled_until
        if oldest is None:
            return
        for views in self._views.values():
            while len(views) > 1 and views[0].stamp_ns < oldest - self.gap_ns:
                views.popleft()


class ScanLabelling:
    """A run's scan labelling: segmented frames in, labelled scans out to ``submit(scan, log_time)``,
    each at no earlier a log time than the frames submitted before it (outputs stay in log-time
    order). Without scan topics it does nothing."""

    def __init__(self, labeller: ScanLabeller | None, submit: Callable[[LabelledScan, int], None]) -> None:
        self.labeller, self.submit = labeller, submit
        self.report = labeller.report if labeller is not None else None
        self._last_log_ns = 0

    @classmethod
    def start(
        cls,
        log: LogLike,
        topics: Sequence[str],
        cameras: Sequence[str],
        options: PointLabelOptions,
        submit: Callable[[LabelledScan, int], None],
        *,
        world_frame: str | None = None,
        voxels: VoxelLabels | None = None,
        pose: PoseSource | None = None,
    ) -> ScanLabelling:
        if not topics:
            return cls(None, submit)
        scans = read_ahead(ScanReader(log, topics, world_frame=world_frame, pose=pose))
        return cls(ScanLabeller(scans, cameras, options, voxels), submit)

    def frame(self, frame: Frame, seg: FrameSegmentation | None) -> None:
        self._last_log_ns = max(self._last_log_ns, frame.rgb_log_time_ns)
        if self.labeller is not None and seg is not None:
            self._send(self.labeller.add(frame, seg))

    def finish(self) -> None:
        if self.labeller is not None:
            self._send(self.labeller.finish())

    def _send(self, labelled: list[LabelledScan]) -> None:
        for item in labelled:
            self.submit(item, max(item.scan.log_time_ns, self._last_log_ns))

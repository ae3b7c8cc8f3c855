"""LiDAR scans from a log with their poses: each point placed in the world at its own time.

A :class:`ScanReader` reads the scan topics and the TF in one pass of its own (beside the frame
reader's, so neither waits for the other), holds each scan until the TF covers its last point's
time (at most ``wait_s`` of log time), and gives it with ``world_from_lidar`` at its stamp and its
points in the world frame. A scan whose points carry times (``sources.pointcloud``) is deskewed:
each point is moved with the TF at its own time, to the millisecond, so a scan taken while the
robot drives is not smeared by the robot's motion. Scans the TF does not reach are skipped and
counted with the reason.
"""

from __future__ import annotations

import queue
import threading
from collections import Counter, deque
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np

from otas_logs.errors import InputLogError, SchemaError
from otas_logs.frames.buffers import pose_edge, stamp_of, transform_of
from otas_logs.frames.tf_buffer import TfBuffer, TfCycleError, TfLookupError
from otas_logs.geometry.series import ExtrapolationError
from otas_logs.sources.foxglove import is_static_transforms
from otas_logs.sources.log_input import LogLike, as_log_input
from otas_logs.sources.log_message import LogMessage
from otas_logs.sources.messages import MessageStream
from otas_logs.sources.pointcloud import PointCloud, decode_point_cloud

__all__ = [
    "PoseSource",
    "Scan",
    "ScanReader",
    "ScanReport",
    "read_ahead",
]

_MS = 1_000_000
TF_TOPICS = ("/tf", "/tf_static")


@dataclass(frozen=True)
class Scan:
    """One LiDAR scan: the points as the sensor gave them and where they were in the world."""

    index: int  # per topic, in stamp order of the scans given
    topic: str
    log_time_ns: int
    cloud: PointCloud  # points in the LiDAR frame (``cloud.frame_id``)
    world_frame: str
    world_from_lidar: np.ndarray  # (4, 4) float64 at ``stamp_ns``
    points_world_m: np.ndarray  # (N, 3) float64, each point at its own time when deskewed
    deskewed: bool

    @property
    def stamp_ns(self) -> int:
        return self.cloud.stamp_ns


@dataclass(frozen=True)
class PoseSource:
    """A pose topic the frames are read with (``--pose-topic``): its type (normalised, e.g.
    ``nav_msgs/Odometry``) and, for PoseStamped, the frame it places (``--pose-child-frame``)."""

    topic: str
    type_name: str
    child_frame: str | None = None


@dataclass
class ScanReport:
    scans: Counter[str] = field(default_factory=Counter)  # per topic
    skipped: Counter[str] = field(default_factory=Counter)
    notes: list[str] = field(default_factory=list)

    def describe(self) -> str:
        parts = [f"{n} scans on {t}" for t, n in sorted(self.scans.items())]
        parts += [f"{n} skipped: {why}" for why, n in sorted(self.skipped.items())]
        return "; ".join(parts + self.notes)


@dataclass
class _Pending:
    topic: str
    log_time_ns: int
    cloud: PointCloud


class ScanReader:
    """Iterate once over the scans of ``topics``, in log-time order, with their world poses."""

    def __init__(
        self,
        log: LogLike,
        topics: Sequence[str],
        *,
        world_frame: str | None = None,
        wait_s: float = 2.0,
        tf_topics: Sequence[str] = TF_TOPICS,
        pose: PoseSource | None = None,
    ) -> None:
        """``pose``: the frames' pose topic, which then replaces the dynamic TF for the scans too."""
        self.log = as_log_input(log)
        self.topics = tuple(topics)
        self.world_frame = world_frame
        self.wait_ns = round(wait_s * 1e9)
        self.tf_topics = tuple(tf_topics)
        self.pose = pose
        self.tf = TfBuffer()
        self.report = ScanReport()
        self._index: Counter[str] = Counter()
        self._notes: set[str] = set()

    def __iter__(self) -> Iterator[Scan]:
        pose_topics = {self.pose.topic} if self.pose is not None else set()
        stream = MessageStream(self.log, {*self.topics, *self.tf_topics, *pose_topics})
        pending: deque[_Pending] = deque()
        for message in stream:
            if message.topic in pose_topics:
                self._add_pose(message)
            elif message.topic in self.tf_topics:
                self._add_tf(message)
            else:
                cloud = self._decode(message)
                if cloud is not None:
                    pending.append(_Pending(message.topic, message.log_time_ns, cloud))
            while pending and self._due(pending[0], message.log_time_ns):
                yield from self._emit(pending.popleft())
        while pending:
            yield from self._emit(pending.popleft())

    def _decode(self, message: LogMessage) -> PointCloud | None:
        try:
            cloud = decode_point_cloud(message.decoded(), message.topic)
        except SchemaError as err:
            raise InputLogError(f"{self.log}: {err}") from err
        if cloud.time_note:
            self._note(f"{message.topic}: {cloud.time_note}")
        return cloud

    def _add_tf(self, message: LogMessage) -> None:
        static = message.topic.endswith("tf_static") or is_static_transforms(message.topic, message.type_name)
        for t in message.decoded().transforms:
            if self.pose is not None and not static:
                continue  # the pose topic replaces the dynamic TF, as for the frames
            transform = transform_of(t.transform)
            parent, child = str(t.header.frame_id), str(t.child_frame_id)
            if transform.problem() is not None or parent.lstrip("/") == child.lstrip("/"):
                continue  # the frame reader counts these; a scan's lookup would fail on them anyway
            try:
                self.tf.add(parent, child, stamp_of(t), transform, static=static)
            except TfCycleError as err:
                raise TfCycleError(f"{message.topic}: {err}") from err

    def _add_pose(self, message: LogMessage) -> None:
        assert self.pose is not None, "only with a pose topic"
        msg = message.decoded()
        child, transform = pose_edge(msg, self.pose.type_name, self.pose.child_frame)
        parent = str(msg.header.frame_id)
        if not child or transform.problem() is not None or parent.lstrip("/") == child.lstrip("/"):
            return
        try:
            self.tf.add(parent, child, stamp_of(msg), transform, static=False)
        except TfCycleError as err:
            raise TfCycleError(f"{message.topic}: {err}") from err

    def _world(self, frame: str) -> str | None:
        if self.world_frame is None and frame.lstrip("/") in self.tf.frames:
            self.world_frame = self.tf.root(frame)
        return self.world_frame

    def _due(self, head: _Pending, clock_ns: int) -> bool:
        if clock_ns > head.log_time_ns + self.wait_ns:
            return True
        world, frame = self._world(head.cloud.frame_id), head.cloud.frame_id
        last = head.cloud.stamp_ns + _latest_offset(head.cloud)
        return (
            world is not None and frame.lstrip("/") in self.tf.frames and self.tf.covers(world, frame, last)
        )

    def _emit(self, head: _Pending) -> Iterator[Scan]:
        cloud, frame = head.cloud, head.cloud.frame_id
        world = self._world(frame)
        try:
            if world is None:
                raise TfLookupError(f"the LiDAR frame {frame!r} is not in the TF tree")
            world_from_lidar = self.tf.lookup(world, frame, cloud.stamp_ns).matrix()
            points, deskewed = self._place(cloud, world, world_from_lidar)
        except (TfLookupError, ExtrapolationError) as err:
            self._skip(f"{head.topic}: no pose for the scan", str(err))
            return
        index = self._index[head.topic]
        self._index[head.topic] += 1
        self.report.scans[head.topic] += 1
        self.tf.prune(cloud.stamp_ns - self.wait_ns)
        yield Scan(index, head.topic, head.log_time_ns, cloud, world, world_from_lidar, points, deskewed)

    def _place(self, cloud: PointCloud, world: str, world_from_lidar: np.ndarray) -> tuple[np.ndarray, bool]:
        xyz = cloud.xyz_m.astype(np.float64)
        offsets = cloud.time_offset_ns
        if offsets is None or len(xyz) == 0 or not (offsets != 0).any():
            return xyz @ world_from_lidar[:3, :3].T + world_from_lidar[:3, 3], False
        out = np.empty_like(xyz)
        buckets = np.round(offsets / _MS).astype(np.int64)  # the pose to the millisecond
        order = np.argsort(buckets, kind="stable")
        keys, starts = np.unique(buckets[order], return_index=True)
        for key, lo, hi in zip(keys, starts, [*starts[1:], len(order)], strict=True):
            pose = self.tf.lookup(world, cloud.frame_id, cloud.stamp_ns + int(key) * _MS).matrix()
            rows = order[lo:hi]
            out[rows] = xyz[rows] @ pose[:3, :3].T + pose[:3, 3]
        return out, True

    def _skip(self, reason: str, detail: str) -> None:
        self.report.skipped[reason] += 1
        self._note(f"{reason}: {detail}")

    def _note(self, text: str) -> None:
        if text not in self._notes:  # the first instance of each, not one per scan
            self._notes.add(text)
            self.report.notes.append(text)


def _latest_offset(cloud: PointCloud) -> int:
    offsets = cloud.time_offset_ns
    return 0 if offsets is None or len(offsets) == 0 else max(int(offsets.max()), 0)


_DONE = object()


def read_ahead(items: Iterable[Scan], size: int = 4) -> Iterator[Scan]:
    """``items`` produced on a thread of its own, at most ``size`` ahead of the consumer (a model
    loop need not wait for a scan's decoding and deskewing); its error is raised here."""
    ready: queue.Queue[object] = queue.Queue(maxsize=size)
    stop = threading.Event()

    def put(item: object) -> bool:
        while not stop.is_set():
            try:
                ready.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def produce() -> None:
        try:
            for item in items:
                if not put(item):
                    return
            put(_DONE)
        except BaseException as err:  # handed to the consumer, which raises it
            put(err)

    worker = threading.Thread(target=produce, name="otas-scan-reader", daemon=True)
    worker.start()
    try:
        while True:
            item = ready.get()
            if item is _DONE:
                return
            if isinstance(item, BaseException):
                raise item
            yield item  # type: ignore[misc]
    finally:
        stop.set()
        worker.join(timeout=5.0)

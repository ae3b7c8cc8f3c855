"""Reading fields of decoded ROS messages, and a buffer of messages sorted by header stamp.

Works on messages from mcap_ros2 and rosbags alike (attribute access only), in the ROS 2 and the
ROS 1 definitions: the message types the reader uses differ only in CameraInfo's ``d k r p``
(ROS 1: ``D K R P``) and the ROS 1 header's ``seq``, which is not read.
"""

from __future__ import annotations

import bisect
from typing import Any

from otas_logs.geometry.camera import CameraIntrinsics
from otas_logs.geometry.transforms import RigidTransform

__all__ = ["StampedBuffer", "intrinsics_of", "pose_edge", "pose_of", "stamp_of", "transform_of"]

_SECOND = 1_000_000_000


def stamp_of(msg: Any) -> int:
    return int(msg.header.stamp.sec) * _SECOND + int(msg.header.stamp.nanosec)


def intrinsics_of(msg: Any) -> CameraIntrinsics:
    k = [float(x) for x in _either(msg, "k", "K")]
    return CameraIntrinsics(
        int(msg.width), int(msg.height), k[0], k[4], k[2], k[5],
        str(msg.distortion_model) or "plumb_bob", tuple(float(x) for x in _either(msg, "d", "D")),
    )  # fmt: skip


def _either(msg: Any, ros2: str, ros1: str) -> Any:
    return getattr(msg, ros2) if hasattr(msg, ros2) else getattr(msg, ros1)


def transform_of(t: Any) -> RigidTransform:
    tr, q = t.translation, t.rotation
    return RigidTransform(
        (float(tr.x), float(tr.y), float(tr.z)), (float(q.x), float(q.y), float(q.z), float(q.w))
    )


def pose_of(p: Any) -> RigidTransform:
    pos, q = p.position, p.orientation
    return RigidTransform(
        (float(pos.x), float(pos.y), float(pos.z)), (float(q.x), float(q.y), float(q.z), float(q.w))
    )


def pose_edge(msg: Any, kind: str, child_frame: str | None) -> tuple[str | None, RigidTransform]:
    """A pose message's ``(child, parent_from_child)``, its parent the header's frame: Odometry and
    TransformStamped name the child; PoseStamped and PoseWithCovarianceStamped do not, so it is
    ``child_frame`` (None when not given). ``kind``: the normalised type name."""
    if kind == "geometry_msgs/TransformStamped":
        return str(msg.child_frame_id), transform_of(msg.transform)
    if kind == "nav_msgs/Odometry":
        return str(msg.child_frame_id), pose_of(msg.pose.pose)
    pose = msg.pose.pose if kind == "geometry_msgs/PoseWithCovarianceStamped" else msg.pose
    return child_frame, pose_of(pose)


class StampedBuffer:
    """Messages sorted by header stamp, for nearest and latest-before lookups.

    At most ``limit`` items: pruning follows the stamps, and stamps that never advance (all zero,
    say) would otherwise keep every message of the log.
    """

    def __init__(self, limit: int | None = None) -> None:
        if limit is not None and limit < 1:
            raise ValueError(f"StampedBuffer limit must be at least 1, got {limit}")
        self.limit = limit
        self.stamps: list[int] = []
        self.items: list[Any] = []

    def add(self, stamp_ns: int, item: Any) -> int:
        """Insert in stamp order; returns how many of the oldest-stamped items the bound dropped."""
        i = bisect.bisect_right(self.stamps, stamp_ns)
        self.stamps.insert(i, stamp_ns)
        self.items.insert(i, item)
        over = 0 if self.limit is None else len(self.stamps) - self.limit
        if over > 0:
            del self.stamps[:over]
            del self.items[:over]
        return max(over, 0)

    def prune(self, before_ns: int, *, keep_one: bool) -> None:
        i = bisect.bisect_left(self.stamps, before_ns) - (1 if keep_one else 0)
        if i > 0:
            del self.stamps[:i]
            del self.items[:i]

    def nearest(self, stamp_ns: int, slop_ns: int) -> int | None:
        i = bisect.bisect_left(self.stamps, stamp_ns)
        best = min(
            (j for j in (i - 1, i) if 0 <= j < len(self.stamps)),
            key=lambda j: abs(self.stamps[j] - stamp_ns),
            default=None,
        )
        return best if best is not None and abs(self.stamps[best] - stamp_ns) <= slop_ns else None

    def at_or_before(self, stamp_ns: int) -> int | None:
        i = bisect.bisect_right(self.stamps, stamp_ns) - 1
        if i >= 0:
            return i
        return 0 if self.stamps else None  # late info: the first one after

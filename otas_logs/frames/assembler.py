"""Approximate-time assembly of RGB-D frames with poses, streaming over a log in log-time order.

Each colour image waits (in log time, at most ``wait_s``) until its depth partner is settled
(a depth stamped beyond its stamp plus the slop has arrived), its pose is covered by the TF
samples, and a camera info is known; then it is matched and emitted. Buffers are pruned as the
log advances, so memory depends on the wait window, not on the log's length; each is also bounded
by count, since a log whose times or stamps never advance (all zero) would never prune them:
beyond ``max_pending`` waiting images the oldest is assembled without waiting, and beyond their
bounds the oldest depth images and camera infos are dropped, each counted in the report.

Transforms and poses with NaN, inf or a zero quaternion are ignored and counted, so a pose is
never NaN; a transform that would close a loop in the TF tree stops the read (TfCycleError).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from otas_logs.errors import ImageSizeError, InputLogError, OtasError, SchemaError
from otas_logs.frames.buffers import StampedBuffer, intrinsics_of, pose_edge, stamp_of, transform_of
from otas_logs.frames.clocks import clocks_apart, when
from otas_logs.frames.options import ReaderOptions
from otas_logs.frames.records import Frame, ReadReport
from otas_logs.frames.registration import (
    is_registered,
    register_depth,
    undistort_depth,
    undistort_rgb,
    undistorted,
)
from otas_logs.frames.tf_buffer import TfBuffer, TfCycleError, TfLookupError
from otas_logs.frames.topics import ResolvedTopics
from otas_logs.geometry.camera import CameraIntrinsics
from otas_logs.geometry.series import ExtrapolationError
from otas_logs.geometry.transforms import RigidTransform
from otas_logs.ros.typestore import VIDEO_TYPE
from otas_logs.sources import images
from otas_logs.sources.foxglove import is_static_transforms
from otas_logs.sources.log_message import LogMessage
from otas_logs.sources.video import VideoDecoder

__all__ = ["FrameAssembler"]

_SECOND = 1_000_000_000


@dataclass
class _Pending:
    stamp_ns: int
    log_time_ns: int
    msg: Any
    rgb: np.ndarray | None = None  # decoded already (video, which decodes in stream order)


def _pending_bound(rate_hz: float, wait_s: float) -> int:
    """Twice the images one wait window holds at the colour rate, within 16..256."""
    return min(max(math.ceil(2 * wait_s * rate_hz), 16), 256)


class FrameAssembler:
    """Feed messages with :meth:`push`; frames come out in stamp order; call :meth:`finish` last."""

    def __init__(
        self,
        topics: ResolvedTopics,
        options: ReaderOptions,
        report: ReadReport,
        *,
        source: str = "",
        label: str = "",
    ) -> None:
        self.topics, self.options, self.report = topics, options, report
        self.source = source  # the log, named in errors that end the read
        self.label = label  # the camera, in skip reasons, when several cameras share the report
        self._sources = topics.sources  # one record shared by every frame
        rate = topics.rgb_rate_hz or 30.0
        slop_ms = options.slop_ms if options.slop_ms is not None else min(0.5e3 / rate, 50.0)
        self.slop_ns = round(slop_ms * 1e6)
        self.wait_ns = round(options.wait_s * _SECOND)
        self.tf = TfBuffer(tolerance_ns=round(options.tf_tolerance_ms * 1e6))
        self.max_pending = options.max_pending or _pending_bound(rate, options.wait_s)
        self._pending: deque[_Pending] = deque()
        # depth and infos may come faster than colour: room for 4 stamps per waiting image
        self._depth = StampedBuffer(4 * self.max_pending)
        self._used_depth: set[int] = set()
        self._infos = StampedBuffer(4 * self.max_pending)
        self._depth_infos = StampedBuffer(4 * self.max_pending)
        self._clock_ns = 0
        self._newest_rgb_ns: int | None = None
        self._accepted = 0
        self._emitted = 0
        self._last_key: np.ndarray | None = None
        self.first_errors: dict[str, str] = {}
        self.note_details: dict[str, str] = {}  # the first instance of a report note, for warnings
        self.pose_child = options.pose_child_frame
        self._early_poses: list[tuple[str, int, RigidTransform]] = []
        self.world_frame = options.world_frame
        self.done = False
        self.clock = topics.clock
        self._pruned_for: int | None = None  # the stamp the buffers were last pruned against
        self._video = VideoDecoder(topics.rgb) if topics.rgb_type == VIDEO_TYPE else None
        self.selected = 0  # colour images in the --start/--end range
        self._jumped_from_ns = -1  # the newest colour stamp before the clock went back
        self._tf_span: tuple[int, int] | None = None  # the dynamic TF (or pose) stamps seen
        self._start_ns, self._end_ns = options.selection_ns(topics.start_ns or 0)

    @property
    def waiting_since_ns(self) -> int | None:
        """The earliest log time of a colour image still waiting for its partners (None: none):
        no later frame of this camera can have an earlier colour log time."""
        return min((p.log_time_ns for p in self._pending), default=None)

    @property
    def video(self) -> bool:
        """Whether the colour topic is a video stream (decoded from its keyframes on)."""
        return self._video is not None

    @property
    def selection_ns(self) -> tuple[int | None, int | None]:
        """The --start and --end range in log time (None: open)."""
        return self._start_ns, self._end_ns

    # -- input -------------------------------------------------------------------------------
    def push(self, message: LogMessage) -> Iterator[Frame]:
        if self.done:  # --max-frames reached: nothing more is buffered
            return
        self._clock_ns = max(self._clock_ns, message.log_time_ns)
        topic, t, log_ns = message.topic, self.topics, message.log_time_ns
        if topic == t.rgb:
            self._add_rgb(message)
        elif topic == t.depth:
            msg = message.decoded()
            self._bounded(self._depth.add(self._stamp(msg, log_ns), msg), f"depth images dropped on {topic}")
        elif topic in t.tf:
            static = topic == "/tf_static" or is_static_transforms(topic, message.type_name)
            self._add_tf(topic, message.decoded(), log_ns, static=static)
        elif topic == t.pose:
            self._add_pose(message.decoded(), log_ns)
        if topic == t.camera_info:
            msg = message.decoded()
            entry = (intrinsics_of(msg), msg.header.frame_id)
            self._bounded(
                self._infos.add(self._stamp(msg, log_ns), entry), f"camera infos dropped on {topic}"
            )
        if topic == t.depth_camera_info:
            msg = message.decoded()
            entry = (intrinsics_of(msg), msg.header.frame_id)
            dropped = self._depth_infos.add(self._stamp(msg, log_ns), entry)
            self._bounded(dropped, f"camera infos dropped on {topic}")
        if self._pending or topic == t.rgb:  # else nothing waits, and the pruning cut has not moved
            yield from self._drain(final=False)

    def _stamp(self, msg: Any, log_time_ns: int) -> int:
        """The time a message is synchronised on: its header stamp, or with --clock log its log time."""
        return log_time_ns if self.clock == "log" else stamp_of(msg)

    def finish(self) -> Iterator[Frame]:
        yield from self._drain(final=True)

    def note_warnings(self) -> list[str]:
        """One line per kind of unusable input seen, with its count and its first instance."""
        return [f"{self.report.notes[w]} {w} (first: {d})" for w, d in self.note_details.items()]

    def _add_rgb(self, message: LogMessage) -> None:
        msg = message.decoded()
        stamp = self._stamp(msg, message.log_time_ns)
        went_back = self._went_back(stamp, message.log_time_ns)
        # before the selection: buffers are pruned against it even while frames are skipped
        self._newest_rgb_ns = stamp if self._newest_rgb_ns is None else max(self._newest_rgb_ns, stamp)
        if self.pose_child is None and self.topics.pose:
            self.pose_child = self.options.camera_frame or msg.header.frame_id
            for parent, pose_stamp, transform in self._early_poses:
                self._add_pose_edge(parent, self.pose_child, pose_stamp, transform)
            self._early_poses.clear()
        # the selection is on log time, whichever clock synchronises
        before = self._start_ns is not None and message.log_time_ns < self._start_ns
        if before or (self._end_ns is not None and message.log_time_ns >= self._end_ns):
            if self._video is not None and before:  # a later frame may need the packet
                self._video_step(msg, stamp, hold=True)
            return
        self.selected += 1
        rgb = None if self._video is None else self._video_step(msg, stamp, hold=False)
        if went_back is not None:
            self._skip(*went_back)
            return
        if self._video is not None and rgb is None:
            self._skip(
                "video frame not decodable",
                f"{self.topics.rgb!r}: no frame before the stream's first keyframe, or a packet the "
                "decoder gave no frame for (B-frames are not supported)",
            )
            return
        pending = _Pending(stamp, message.log_time_ns, msg, rgb)
        if self._pending and stamp < self._pending[-1].stamp_ns:
            items = sorted([*self._pending, pending], key=lambda p: p.stamp_ns)
            self._pending = deque(items)
        else:
            self._pending.append(pending)

    def _bounded(self, dropped: int, what: str) -> None:
        """Count what a buffer's bound dropped (only when stamps stop advancing, or a topic floods)."""
        if dropped:
            self.report.note(f"{what}: over {4 * self.max_pending} buffered (stamps not advancing?)", dropped)

    def _usable(self, topic: str, edge: str, transform: RigidTransform) -> bool:
        problem = transform.problem()
        if problem is not None:
            what = f"transforms ignored on {topic}: NaN, inf or a zero quaternion"
            self.report.note(what)
            self.note_details.setdefault(what, f"{topic} {edge}: {problem}")
        return problem is None

    def _video_step(self, msg: Any, stamp: int, *, hold: bool) -> np.ndarray | None:
        """Feed one video packet to the decoder (``hold``: before the selection, kept if needed)."""
        assert self._video is not None
        try:
            if hold:
                self._video.hold(msg.format, bytes(msg.data))
                return None
            return self._video.decode(msg.format, bytes(msg.data))
        except OtasError as err:
            where = f"{self.source}: " if self.source else ""
            raise InputLogError(f"{where}{self.topics.rgb!r} at stamp {when(stamp)}: {err}") from err

    def _went_back(self, stamp: int, log_time_ns: int) -> tuple[str, str] | None:
        """A skip reason when a colour stamp repeats the newest one, or is before it by more than
        the wait window (the camera's clock jumped back; the frames after it are skipped too,
        until the stamps pass where they were)."""
        newest = self._newest_rgb_ns
        if newest is None or self.clock == "log":
            return None
        if stamp > newest - self.wait_ns and stamp != newest and stamp > self._jumped_from_ns:
            return None
        if stamp == newest:
            detail = f"{self.topics.rgb!r} has several images stamped {when(stamp)}: the driver's "
            return "repeated colour stamp", detail + "stamps repeat; `clock='log'` synchronises on log time"
        self._jumped_from_ns = max(self._jumped_from_ns, newest)
        return "colour stamp went back", (
            f"the header stamps on {self.topics.rgb!r} went back {(newest - stamp) / _SECOND:.3f} s "
            f"(to {when(stamp)}) at log time {when(log_time_ns)}: the camera's clock jumped; "
            "`clock='log'` synchronises on log time"
        )

    def _add_tf(self, topic: str, msg: Any, log_time_ns: int, *, static: bool) -> None:
        for t in msg.transforms:
            if self.topics.pose and not static:
                continue  # a pose topic replaces the dynamic TF
            parent, child, transform = t.header.frame_id, t.child_frame_id, transform_of(t.transform)
            if not self._usable(topic, f"{parent} -> {child}", transform):
                continue
            if parent.lstrip("/") == child.lstrip("/"):  # tf2 ignores these too
                self.report.note(f"transforms ignored on {topic}: a frame to itself ({child!r})")
                continue
            try:
                stamp = self._stamp(t, log_time_ns)
                dropped = self.tf.add(parent, child, stamp, transform, static=static)
                if not static:
                    self._saw_tf(stamp)
            except TfCycleError as err:
                raise TfCycleError(f"{topic}: {err}") from err
            self._tf_dropped(dropped)

    def _tf_dropped(self, dropped: int) -> None:
        if dropped:
            limit = self.tf.max_samples
            what = f"TF samples dropped: over {limit} buffered per edge (stamps not advancing?)"
            self.report.note(what, dropped)

    def _saw_tf(self, stamp_ns: int) -> None:
        """Widen the span of dynamic TF and pose stamps seen (never pruned: said when clocks differ)."""
        first, last = self._tf_span or (stamp_ns, stamp_ns)
        self._tf_span = (min(first, stamp_ns), max(last, stamp_ns))

    def _add_pose(self, msg: Any, log_time_ns: int) -> None:
        stamp = self._stamp(msg, log_time_ns)
        self._saw_tf(stamp)
        child, transform = pose_edge(msg, str(self.topics.pose_type), self.pose_child)
        if child is None:  # a PoseStamped's camera pose, once the first image names the camera's frame
            if self._usable(str(self.topics.pose), msg.header.frame_id, transform):
                self._early_poses.append((msg.header.frame_id, stamp, transform))
                if len(self._early_poses) > 4 * self.max_pending:  # a long log with no image yet
                    del self._early_poses[0]
                    self.report.note(f"poses dropped on {self.topics.pose}: before any colour image")
            return
        if self._usable(str(self.topics.pose), f"{msg.header.frame_id} -> {child}", transform):
            self._add_pose_edge(msg.header.frame_id, child, stamp, transform)

    def _add_pose_edge(self, parent: str, child: str, stamp_ns: int, transform: RigidTransform) -> None:
        try:
            self._tf_dropped(self.tf.add(parent, child, stamp_ns, transform, static=False))
        except TfCycleError as err:
            raise TfCycleError(f"{self.topics.pose}: {err}") from err

    # -- output ------------------------------------------------------------------------------
    def _settled(self, head: _Pending) -> bool:
        if self._clock_ns > head.log_time_ns + self.wait_ns:
            return True
        if self.topics.depth and (
            not self._depth.stamps or self._depth.stamps[-1] <= head.stamp_ns + self.slop_ns
        ):
            return False
        if not self._infos.stamps:
            return False
        if self.options.with_pose:
            frame_id = self._camera_frame(head)
            world = self._world(frame_id)
            return world is not None and self.tf.covers(world, frame_id, head.stamp_ns)
        return True

    def _due(self, *, final: bool) -> bool:
        if final or self._settled(self._pending[0]):
            return True
        if len(self._pending) > self.max_pending:  # log time is not advancing: do not wait forever
            self.report.note(
                f"frames assembled without waiting their {self.options.wait_s:g} s: "
                f"over {self.max_pending} colour images waiting (log times not advancing?)"
            )
            return True
        return False

    def _drain(self, *, final: bool) -> Iterator[Frame]:
        while self._pending and not self.done and self._due(final=final):
            head = self._pending.popleft()
            frame = self._assemble(head)
            if frame is not None:
                yield frame
        # nothing older than the oldest frame still to come can be needed again
        oldest = self._pending[0].stamp_ns if self._pending else self._newest_rgb_ns
        if oldest is not None and oldest != self._pruned_for:  # the cut moves only with the images
            self._pruned_for = oldest
            depth_cut = oldest - self.slop_ns
            self._depth.prune(depth_cut, keep_one=False)
            if self._used_depth and min(self._used_depth) < depth_cut:  # a long log would grow the set
                self._used_depth = {s for s in self._used_depth if s >= depth_cut}
            self._infos.prune(oldest, keep_one=True)
            self._depth_infos.prune(oldest, keep_one=True)
            self.tf.prune(oldest - self.wait_ns)

    def _skip(self, reason: str, detail: str | None = None) -> None:
        """Count a colour frame not emitted; with several cameras the reason names the camera."""
        key = f"{self.label}: {reason}" if self.label else reason
        self.report.skip(key)
        if detail is not None:
            self.first_errors.setdefault(key, detail)

    @property
    def emitted(self) -> int:
        """Frames this camera gave."""
        return self._emitted

    def _camera_frame(self, head: _Pending) -> str:
        """The colour camera's frame: --camera-frame, else what its images' headers name."""
        return self.options.camera_frame or str(head.msg.header.frame_id)

    def _world(self, frame_id: str) -> str | None:
        if self.world_frame is None and frame_id.lstrip("/") in self.tf.frames:
            self.world_frame = self.tf.root(frame_id)
        return self.world_frame

    def _assemble(self, head: _Pending) -> Frame | None:
        info_index = self._infos.at_or_before(head.stamp_ns)
        if info_index is None:
            self._skip(
                "no camera info", f"no message on {self.topics.camera_info!r} before the frame was due"
            )
            return None
        intrinsics, _ = self._infos.items[info_index]
        problem = intrinsics.problem()
        if problem is not None:
            self._skip("invalid camera info", f"camera info {self.topics.camera_info!r}: {problem}")
            return None
        depth_index = None
        if self.topics.depth:
            depth_index = self._depth.nearest(head.stamp_ns, self.slop_ns)
            if depth_index is None or self._depth.stamps[depth_index] in self._used_depth:
                self._skip(
                    "no depth within slop",
                    f"no unused depth on {self.topics.depth!r} within {self.slop_ns / 1e6:.1f} ms",
                )
                return None
        pose = self._lookup_pose(head)
        if self.options.with_pose and pose is None:
            return None
        if not self._keep(pose):
            return None
        if depth_index is not None:
            self._used_depth.add(self._depth.stamps[depth_index])
        return self._build(head, intrinsics, self._infos.stamps[info_index], depth_index, pose)

    def _lookup_pose(self, head: _Pending) -> np.ndarray | None:
        if not self.options.with_pose:
            return None
        frame_id = self._camera_frame(head)
        if not frame_id.strip("/"):
            self._skip(
                "no camera frame",
                f"images on {self.topics.rgb!r} have an empty frame_id, so their pose cannot be looked "
                "up: name the camera's optical frame with `camera_frame`, or read without poses "
                "(`with_pose=False`)",
            )
            return None
        world = self._world(frame_id)
        try:
            if world is None:
                raise TfLookupError(
                    f"camera frame {frame_id!r} is not in the TF tree and no `world_frame` was given"
                )
            pose = self.tf.lookup(world, frame_id, head.stamp_ns).matrix()
        except TfLookupError as err:
            self._skip("no TF path", str(err))
        except ExtrapolationError as err:
            apart = None
            if self._tf_span is not None:
                poses = "the TF" if self.topics.pose is None else f"the poses on {self.topics.pose!r}"
                image = f"the colour images on {self.topics.rgb!r} are stamped"
                apart = clocks_apart(image, head.stamp_ns, f"{poses} are stamped", *self._tf_span)
            self._skip("pose outside the TF time range", apart or str(err))
        else:
            if np.isfinite(pose).all():  # unusable samples never enter the buffer; this is a guard
                return pose
            self._skip("non-finite pose", f"{world} -> {frame_id} at {head.stamp_ns} ns: {pose.tolist()}")
        return None

    def _keep(self, pose: np.ndarray | None) -> bool:
        """Stride and keyframe gating, then the frame limit."""
        self._accepted += 1
        if (self._accepted - 1) % self.options.stride:
            return False
        gating = self.options.min_translation_m > 0 or self.options.min_rotation_deg > 0
        if gating and pose is not None and self._last_key is not None:
            moved = np.linalg.norm(pose[:3, 3] - self._last_key[:3, 3])
            cos = (np.trace(self._last_key[:3, :3].T @ pose[:3, :3]) - 1) / 2
            turned = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
            min_m, min_deg = self.options.min_translation_m, self.options.min_rotation_deg
            if not ((min_m > 0 and moved >= min_m) or (min_deg > 0 and turned >= min_deg)):
                self._skip("not a keyframe")
                return False
        if gating and pose is not None:
            self._last_key = pose
        return True

    def _build(
        self,
        head: _Pending,
        intrinsics: CameraIntrinsics,
        info_stamp: int,
        depth_index: int | None,
        pose: np.ndarray | None,
    ) -> Frame | None:
        try:
            if head.rgb is not None:
                rgb = head.rgb
            elif self.topics.rgb_type == "sensor_msgs/CompressedImage":
                rgb = images.compressed_to_rgb(head.msg, expected_size=(intrinsics.width, intrinsics.height))
            else:
                rgb = images.image_to_rgb(head.msg)
            # before the depth: a depth in the image's grid is not in the info's grid either, and
            # would be reported as unregistered
            if (rgb.shape[1], rgb.shape[0]) != (intrinsics.width, intrinsics.height):
                self._skip(
                    "image size differs from camera info",
                    f"{self.topics.rgb!r} is {rgb.shape[1]}x{rgb.shape[0]} but camera info "
                    f"{self.topics.camera_info!r} says {intrinsics.width}x{intrinsics.height}",
                )
                return None
            depth_m, depth_stamp = None, None
            if depth_index is not None:
                depth_stamp = self._depth.stamps[depth_index]
                depth_m = self._depth_in_color(self._depth.items[depth_index], intrinsics, head, depth_stamp)
        except ImageSizeError as err:  # told by the header alone: nothing was decoded
            self._skip(err.reason, str(err))
            return None
        except OtasError as err:
            self._skip("undecodable image", str(err))
            where = f"{self.source}: " if self.source else ""
            raise InputLogError(f"{where}{self.topics.rgb!r} at stamp {head.stamp_ns}: {err}") from err
        if self.options.undistort and any(intrinsics.distortion):
            try:
                rgb = undistort_rgb(rgb, intrinsics)
            except SchemaError as err:  # D unusable for this model: the frame cannot be undistorted
                self._skip("cannot undistort", f"camera info {self.topics.camera_info!r}: {err}")
                return None
            depth_m = None if depth_m is None else undistort_depth(depth_m, intrinsics)
            intrinsics = undistorted(intrinsics)
        frame = Frame(
            index=self._emitted,
            stamp_ns=head.stamp_ns,
            rgb=rgb,
            depth_m=depth_m,
            intrinsics=intrinsics,
            world_from_camera=pose,
            frame_id=self._camera_frame(head),
            world_frame=self.world_frame if pose is not None else None,
            depth_stamp_ns=depth_stamp,
            info_stamp_ns=info_stamp,
            topics=self._sources,
            rgb_log_time_ns=head.log_time_ns,
            camera=self.topics.camera,
        )
        self._emitted += 1
        self.report.frames += 1
        if self.options.max_frames is not None and self._emitted >= self.options.max_frames:
            self.done = True
        return frame

    def _depth_in_color(
        self, msg: Any, color: CameraIntrinsics, head: _Pending, depth_stamp: int
    ) -> np.ndarray:
        max_depth = self.options.max_depth_m
        if self.topics.depth_type == "sensor_msgs/CompressedImage":
            depth_m = images.compressed_to_depth_m(msg, max_depth_m=max_depth)
        else:
            depth_m = images.image_to_depth_m(msg, max_depth_m=max_depth)
        depth_frame, color_frame = msg.header.frame_id, self._camera_frame(head)
        if not depth_frame.strip("/") and not str(head.msg.header.frame_id).strip("/"):
            depth_frame = color_frame  # a driver that names neither frame: both are the camera's
        same_grid = depth_m.shape == (color.height, color.width)
        if depth_frame.lstrip("/") == color_frame.lstrip("/") and same_grid:
            return depth_m  # registered: passes through untouched
        info_index = self._depth_infos.at_or_before(depth_stamp)
        if info_index is None:
            size = f"{depth_m.shape[1]}x{depth_m.shape[0]}"
            if depth_frame.lstrip("/") == color_frame.lstrip("/"):  # same camera, another size
                raise InputLogError(
                    f"depth {self.topics.depth!r} is {size} but the colour image and its camera info "
                    f"{self.topics.camera_info!r} are {color.width}x{color.height} (same frame "
                    f"{color_frame!r}); the depth has no camera info of its own to reproject it with"
                )
            raise InputLogError(
                f"depth {self.topics.depth!r} ({depth_frame!r}, {size}) is not registered to {color_frame!r} "
                "and has no camera info of its own to reproject it with"
            )
        depth_intrinsics = self._depth_infos.items[info_index][0]
        problem = depth_intrinsics.problem()
        if problem is not None:
            raise InputLogError(f"depth camera info {self.topics.depth_camera_info!r}: {problem}")
        color_from_depth = self.tf.lookup(color_frame, depth_frame, depth_stamp).matrix()
        if is_registered(depth_intrinsics, color, color_from_depth):
            return depth_m
        return register_depth(depth_m, depth_intrinsics, color, color_from_depth)

"""The camera frames of an annotated log, for the Rerun recording of ``otas-logs prompt --rrd``.

The annotated MCAP keeps the input's camera topics (passthrough), so the project's ``FrameReader``
reads them again with the topics annotate recorded in its provenance. Reader frames and token
frames are both in log order: the reader is advanced lazily to each token frame's stamp, so at most
its decode queue is held. A token frame the reader has no frame for (a frame it skipped, e.g. no
pose; the log no longer having depth or TF, as after ``--no-passthrough``) still gets an entry from
its own colour image, without depth or pose.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

from otas_logs.errors import InputLogError, OtasError
from otas_logs.formats.annotated_log import TokenFrame
from otas_logs.frames.options import ReaderOptions
from otas_logs.frames.reader import FrameReader
from otas_logs.frames.records import Frame, SourceTopics
from otas_logs.geometry.camera import CameraIntrinsics

__all__ = ["RecordingFrames", "recorded_reader_options"]


def recorded_reader_options(reader_topics: Mapping[str, Any] | None, present: set[str]) -> ReaderOptions:
    """Reader options naming the topics annotate read (its provenance's ``reader_topics``), less
    those the annotated log does not have (depth and poses are optional; the colour image and its
    camera info are left for the reader to find or refuse)."""
    recorded = dict(reader_topics or {})

    def kept(role: str) -> str | None:
        topic = recorded.get(role)
        return topic if isinstance(topic, str) and topic in present else None

    pose = kept("pose")
    return ReaderOptions(
        rgb_topic=kept("rgb"),
        depth_topic=kept("depth") or "",  # "": no depth, rather than another image taken for one
        camera_info_topic=kept("camera_info"),
        pose_topic=pose,
        # without a pose topic or TF every frame would be skipped for want of a pose
        with_pose=pose is not None or "/tf" in present or "/tf_static" in present,
    )


class RecordingFrames:
    """``frame_for(token_frame)``: the reader's frame of that stamp, or one from the token frame."""

    def __init__(
        self, path: Path, reader_topics: Mapping[str, Any] | None, present: set[str], *, camera: str = ""
    ) -> None:
        """``camera``: the name the frames are given (the annotated log's, for the recording)."""
        self.camera = camera
        options = recorded_reader_options(reader_topics, present)
        for role in ("rgb", "camera_info"):  # said here: the reader's hints name annotate's flags
            topic = (reader_topics or {}).get(role)
            if isinstance(topic, str) and topic not in present:
                raise InputLogError(f"{path}: `rrd` needs the camera topic {topic!r}, which the log lacks")
        try:
            self.reader = FrameReader(path, options)
        except OtasError as err:  # before any work: the recording cannot have its camera
            raise InputLogError(f"`rrd` needs the log's camera stream: {err}") from err
        self._frames: Iterator[Frame] | None = iter(self.reader)
        self._next: Frame | None = None
        self._intrinsics: CameraIntrinsics | None = None
        self._count = 0
        self.matched = 0

    def frame_for(self, tf: TokenFrame) -> Frame:
        frame = self._advance_to(tf.stamp_ns)
        width, height = tf.image_size
        index = self._count  # the n-th annotated frame, as annotate's ``frame`` timeline counts
        self._count += 1
        if frame is not None and frame.rgb.shape[:2] == (height, width):
            self.matched += 1
            self._intrinsics = frame.intrinsics
            return replace(frame, index=index, camera=self.camera)
        return self._from_tokens(tf, index)

    def close(self) -> None:
        """Stop the reader's thread (a no-op once it ran to the end)."""
        frames, self._frames = self._frames, None
        if frames is not None and hasattr(frames, "close"):
            frames.close()

    def _advance_to(self, stamp_ns: int) -> Frame | None:
        """The reader's frame stamped ``stamp_ns``, if any; earlier frames are dropped."""
        while self._frames is not None:
            if self._next is None:
                try:
                    self._next = next(self._frames, None)
                except InputLogError:
                    if self.reader.report.frames:
                        raise
                    self._next = None  # no frame could be assembled at all: entries from the tokens
                if self._next is None:
                    self._frames = None
                    return None
            if self._next.stamp_ns > stamp_ns:
                return None  # the reader skipped this frame; keep its frame for a later one
            frame, self._next = self._next, None
            if frame.stamp_ns == stamp_ns:
                return frame
        return None

    def _from_tokens(self, tf: TokenFrame, index: int) -> Frame:
        width, height = tf.image_size
        intrinsics = self._intrinsics
        if intrinsics is None or (intrinsics.width, intrinsics.height) != (width, height):
            # no camera info seen yet: a nominal pinhole, so the 2D views still show the frame
            intrinsics = CameraIntrinsics(width, height, float(width), float(width), width / 2, height / 2)
        topics = self.reader.topics
        return Frame(
            index=index,
            stamp_ns=tf.stamp_ns,
            rgb=tf.rgb_or_black(),
            depth_m=None,
            intrinsics=intrinsics,
            world_from_camera=None,
            frame_id=tf.frame_id,
            world_frame=None,
            depth_stamp_ns=None,
            info_stamp_ns=0,
            topics=SourceTopics(topics.rgb, None, topics.camera_info, topics.pose),
            rgb_log_time_ns=tf.log_time_ns,
            camera=self.camera,
        )

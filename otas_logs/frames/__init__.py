"""Frame assembly: synchronised RGB-D frames with intrinsics and camera poses, from any log."""

from __future__ import annotations

from otas_logs.frames.options import ReaderOptions as ReaderOptions
from otas_logs.frames.reader import FrameReader as FrameReader
from otas_logs.frames.reader import read_frames as read_frames
from otas_logs.frames.reader import same_size_batches as same_size_batches
from otas_logs.frames.records import Frame as Frame
from otas_logs.frames.records import ReadReport as ReadReport

__all__ = [
    "Frame",
    "FrameReader",
    "ReadReport",
    "ReaderOptions",
    "read_frames",
    "same_size_batches",
]

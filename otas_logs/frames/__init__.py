"""Frame assembly: synchronised RGB-D frames with intrinsics and camera poses, from any log."""

from __future__ import annotations

from otas_logs._lazy import lazy_package

# each module and the names it exports, imported on first use (start-up reads no frames)
__all__, __getattr__, __dir__ = lazy_package(
    __name__,
    {
        "options": ("ReaderOptions",),
        "reader": ("FrameReader", "read_frames", "same_size_batches"),
        "records": ("Frame", "ReadReport"),
    },
)

"""The images the ``tune`` page shows: each sample frame once as a JPEG, and per edit each frame's
masks as an indexed-colour PNG at the display size."""

from __future__ import annotations

import io
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from otas_logs.errors import PipelineConfigError

if TYPE_CHECKING:
    from otas_logs.formats.annotated_log import TokenFrame

__all__ = ["DISPLAY_WIDTH", "composite_png", "display_size", "frame_jpeg"]

# Masks are scored at most this wide (the cells' classes resampled to fewer pixels; the page shows
# thumbnails): a quarter of a 640 x 480 frame's pixels, which keeps 32 frames interactive on a CPU.
DISPLAY_WIDTH = 320


def composite_png(labels: np.ndarray, colors: Sequence[tuple[int, int, int]]) -> bytes:
    """One frame's label map as an indexed-colour PNG: the classes' colours, background transparent.

    Indexed (one byte per pixel, Pillow, fastest zlib level): ~0.3 ms for 320x240, where an RGBA PNG
    from OpenCV took 3.3 ms, most of a keystroke's time over 32 frames."""
    from PIL import Image  # noqa: PLC0415

    palette = np.zeros((len(colors) + 1, 3), np.uint8)
    palette[1:] = np.asarray(colors, np.uint8).reshape(-1, 3)
    image = Image.fromarray(np.ascontiguousarray(labels, np.uint8), mode="P")
    image.putpalette(palette.tobytes())
    out = io.BytesIO()
    image.save(out, format="PNG", compress_level=1, transparency=0)  # index 0, background: transparent
    return out.getvalue()


def display_size(height: int, width: int) -> tuple[int, int]:
    """(height, width) the page's masks are scored and sent at: at most ``DISPLAY_WIDTH`` wide."""
    if width <= DISPLAY_WIDTH:
        return height, width
    return max(1, round(height * DISPLAY_WIDTH / width)), DISPLAY_WIDTH


def frame_jpeg(frame: TokenFrame) -> bytes:
    """A sample frame's colour image (black when the log lacks it) as a JPEG, at most 960 px wide: the
    page loads it once and scales its masks over it."""
    import cv2  # noqa: PLC0415

    rgb = frame.rgb_or_black()
    height, width = rgb.shape[:2]
    if width > 960:
        rgb = cv2.resize(rgb, (960, max(1, round(height * 960 / width))), interpolation=cv2.INTER_AREA)
    ok, jpeg = cv2.imencode(".jpg", np.ascontiguousarray(rgb[:, :, ::-1]), [cv2.IMWRITE_JPEG_QUALITY, 85])
    if not ok:
        raise PipelineConfigError("could not encode a frame as JPEG")
    return jpeg.tobytes()

"""Class masks coloured over the frame, as JPEG (``/otas/overlay/compressed``).

Blending happens in OpenCV's BGR order, so the JPEG encoder takes the result as it is: a numpy
channel reversal of a 640x480 frame costs more than the whole blend.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from otas_logs.errors import ShapeError

__all__ = ["encode_jpeg", "overlay_jpeg", "overlay_labels"]


def overlay_labels(
    rgb: np.ndarray, labels: np.ndarray, colors: Sequence[tuple[int, int, int]], alpha: float = 0.5
) -> np.ndarray:
    """(H, W, 3) uint8 frame, (H, W) labels (0 background, i + 1 class i) -> blended (H, W, 3) uint8."""
    import cv2  # noqa: PLC0415

    return cv2.cvtColor(_blend_bgr(rgb, labels, colors, alpha), cv2.COLOR_BGR2RGB)


def overlay_jpeg(
    rgb: np.ndarray,
    labels: np.ndarray,
    colors: Sequence[tuple[int, int, int]],
    alpha: float = 0.5,
    quality: int = 85,
) -> bytes:
    """:func:`overlay_labels` encoded as JPEG."""
    return _imencode(_blend_bgr(rgb, labels, colors, alpha), quality)


def encode_jpeg(rgb: np.ndarray, quality: int = 85) -> bytes:
    import cv2  # noqa: PLC0415

    return _imencode(cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR), quality)


def _blend_bgr(
    rgb: np.ndarray, labels: np.ndarray, colors: Sequence[tuple[int, int, int]], alpha: float
) -> np.ndarray:
    import cv2  # noqa: PLC0415

    if labels.shape != rgb.shape[:2]:
        raise ShapeError("labels", f"{rgb.shape[:2]}", labels.shape)
    lut = np.zeros((256, 1, 3), dtype=np.uint8)
    lut[1 : len(colors) + 1, 0] = np.asarray(colors, dtype=np.uint8).reshape(-1, 3)[:, ::-1]  # BGR
    labels = np.ascontiguousarray(labels, dtype=np.uint8)
    bgr = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR)
    color = cv2.applyColorMap(labels, lut)  # a user colour map is a 256-entry LUT
    blended = cv2.addWeighted(bgr, 1.0 - alpha, color, alpha, 0.0)
    return cv2.copyTo(blended, labels, bgr)  # nonzero labels take the blend, the rest stays


def _imencode(bgr: np.ndarray, quality: int) -> bytes:
    import cv2  # noqa: PLC0415

    ok, data = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RuntimeError("OpenCV failed to encode a JPEG image")
    return data.tobytes()

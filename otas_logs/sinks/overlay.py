"""Class masks coloured over the frame, as JPEG (``/otas/overlay/compressed``)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from otas_logs.errors import ShapeError

__all__ = ["encode_jpeg", "overlay_labels"]


def overlay_labels(
    rgb: np.ndarray, labels: np.ndarray, colors: Sequence[tuple[int, int, int]], alpha: float = 0.5
) -> np.ndarray:
    """(H, W, 3) uint8 frame, (H, W) labels (0 background, i + 1 class i) -> blended (H, W, 3) uint8."""
    import cv2  # noqa: PLC0415

    if labels.shape != rgb.shape[:2]:
        raise ShapeError("labels", f"{rgb.shape[:2]}", labels.shape)
    lut = np.zeros((256, 1, 3), dtype=np.uint8)
    lut[1 : len(colors) + 1, 0] = np.asarray(colors, dtype=np.uint8).reshape(-1, 3)
    labels = np.ascontiguousarray(labels, dtype=np.uint8)
    color = cv2.LUT(cv2.cvtColor(labels, cv2.COLOR_GRAY2RGB), lut)  # OpenCV: ~10x numpy indexing
    blended = cv2.addWeighted(rgb, 1.0 - alpha, color, alpha, 0.0)
    return cv2.copyTo(blended, (labels > 0).view(np.uint8), rgb.copy())


def encode_jpeg(rgb: np.ndarray, quality: int = 85) -> bytes:
    import cv2  # noqa: PLC0415

    ok, data = cv2.imencode(".jpg", np.ascontiguousarray(rgb[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RuntimeError("OpenCV failed to encode a JPEG image")
    return data.tobytes()

"""LiDAR point labels from camera segmentations: each point takes the class of the pixel it projects to.

A point is labelled from a camera view when it lies in front of the camera (beyond
``min_depth_m``), projects inside the image (through the camera's distortion model), and is not
hidden behind a nearer surface in that view. The occlusion test uses the view's own depth image
where it has a valid depth at the pixel (hidden: farther than that depth by more than
``depth_tolerance_m`` + ``depth_tolerance_fraction`` of it) and, elsewhere, the scan itself: the
projected points' nearest depth in each ``zbuffer_cell_px`` cell (hidden: farther than that by
more than ``zbuffer_tolerance_fraction`` of it plus ``depth_tolerance_m``).

Fusion of several views (cameras, or one camera's frames): the view whose best class scores highest
at the point decides (its label, which may be 0 when no class passed there). Points no view sees
are 0, "unlabelled", and have no score (NaN): never a guess.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from otas_logs.errors import ShapeError
from otas_logs.frames.scans import Scan
from otas_logs.geometry.camera import CameraIntrinsics

__all__ = [
    "CameraView",
    "LabelledScan",
    "PointLabelOptions",
    "PointLabels",
    "label_points",
    "project_points",
    "visible_pixels",
]


@dataclass(frozen=True)
class PointLabelOptions:
    """When a point is labelled from a view: time gap, depth limits and the occlusion tolerances.

    Attributes:
        max_gap_ms: A scan is labelled from camera frames at most this far from its stamp (ms).
        min_depth_m: Points nearer the camera than this (metres, along its optical axis) are not seen.
        depth_tolerance_m: Occlusion slack in metres, added to both tests.
        depth_tolerance_fraction: Hidden behind the view's depth image: farther than that depth by
            more than this fraction of it plus ``depth_tolerance_m``.
        zbuffer_cell_px: Side of the cells (pixels) of the scan's own depth buffer, used where the
            view has no valid depth.
        zbuffer_tolerance_fraction: Hidden behind the scan: farther than its cell's nearest point by
            more than this fraction of it plus ``depth_tolerance_m``.
    """

    max_gap_ms: float = 75.0  # a scan is labelled from camera frames at most this far from its stamp
    min_depth_m: float = 0.3
    depth_tolerance_m: float = 0.25
    depth_tolerance_fraction: float = 0.05
    zbuffer_cell_px: int = 8
    zbuffer_tolerance_fraction: float = 0.15


@dataclass(frozen=True)
class CameraView:
    """One camera frame's segmentation, where the camera was, and what it saw (depth)."""

    camera: str
    stamp_ns: int
    labels: np.ndarray  # (H, W) uint8: 0 background, i + 1 class i
    confidence: np.ndarray  # (H, W) float32: the best class's normalised similarity at each pixel
    intrinsics: CameraIntrinsics  # of the labels' pixel grid
    world_from_camera: np.ndarray  # (4, 4) float64, optical frame
    depth_m: np.ndarray | None = None  # (H, W) float32, NaN where invalid
    world_frame: str | None = None  # the frame world_from_camera is in, when known


@dataclass(frozen=True)
class PointLabels:
    label: np.ndarray  # (N,) uint16: 0 unlabelled, i + 1 class i
    score: np.ndarray  # (N,) float32: the deciding view's confidence; NaN where no view sees it
    view: np.ndarray  # (N,) int16: the index of the deciding view; -1 where none

    @property
    def seen(self) -> int:
        return int((self.view >= 0).sum())

    @property
    def labelled(self) -> int:
        return int((self.label > 0).sum())


@dataclass(frozen=True)
class LabelledScan:
    scan: Scan
    labels: PointLabels
    views: tuple[tuple[str, int], ...]  # (camera, frame stamp) of each view, in PointLabels.view order


def label_points(
    points_world_m: np.ndarray, views: Sequence[CameraView], options: PointLabelOptions | None = None
) -> PointLabels:
    """Labels of world points (N, 3) from camera views, fused by the highest score.

    Args:
        points_world_m: (N, 3) points in the views' world frame, metres.
        views: The camera views; a point takes the label of the view with the highest confidence
            among those that see it.
        options: Depth and occlusion limits; None: the defaults.

    Returns:
        Per point: its label (0 where unlabelled or unseen), the deciding view's score (NaN where no
        view sees it) and that view's index (-1 where none).

    Raises:
        ShapeError: When ``points_world_m`` is not (N, 3), or a view's labels, confidence or depth
            do not match its intrinsics' size.
    """
    options = options or PointLabelOptions()
    if points_world_m.ndim != 2 or points_world_m.shape[1] != 3:
        raise ShapeError("points_world_m", "(N, 3)", tuple(points_world_m.shape))
    n = len(points_world_m)
    label = np.zeros(n, dtype=np.uint16)
    score = np.full(n, -np.inf, dtype=np.float32)
    view_index = np.full(n, -1, dtype=np.int16)
    for k, view in enumerate(views):
        _check_view(view)
        index, rows, cols = visible_pixels(points_world_m, view, options)
        confidence = view.confidence[rows, cols].astype(np.float32)
        better = confidence > score[index]
        index, rows, cols = index[better], rows[better], cols[better]
        label[index] = view.labels[rows, cols]
        score[index] = confidence[better]
        view_index[index] = k
    score[view_index < 0] = np.nan
    return PointLabels(label, score, view_index)


def _check_view(view: CameraView) -> None:
    shape = (view.intrinsics.height, view.intrinsics.width)
    for name, array in (("labels", view.labels), ("confidence", view.confidence), ("depth_m", view.depth_m)):
        if array is not None and array.shape != shape:
            raise ShapeError(f"camera view {view.camera!r} {name}", f"{shape} (its intrinsics)", array.shape)


def project_points(points_camera_m: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    """Pixel coordinates (N, 2) of points in the optical frame (z > 0), through the distortion."""
    if not any(intrinsics.distortion):
        z = points_camera_m[:, 2]
        u = intrinsics.fx * points_camera_m[:, 0] / z + intrinsics.cx
        v = intrinsics.fy * points_camera_m[:, 1] / z + intrinsics.cy
        return np.stack([u, v], axis=1)
    import cv2  # noqa: PLC0415 - only distorted cameras need OpenCV

    k, d = intrinsics.k, np.asarray(intrinsics.distortion, dtype=np.float64)
    zero = np.zeros(3)
    pts = np.ascontiguousarray(points_camera_m, dtype=np.float64).reshape(-1, 1, 3)
    if intrinsics.distortion_model == "equidistant":
        pixels, _ = cv2.fisheye.projectPoints(pts, zero, zero, k, d[:4])
    else:
        pixels, _ = cv2.projectPoints(pts, zero, zero, k, d)
    return pixels.reshape(-1, 2)


def visible_pixels(
    points_world_m: np.ndarray, view: CameraView, options: PointLabelOptions
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The points a view sees: their indices and pixel rows and columns."""
    camera_from_world = np.linalg.inv(view.world_from_camera)
    points = points_world_m @ camera_from_world[:3, :3].T + camera_from_world[:3, 3]
    h, w = view.labels.shape
    index = np.flatnonzero(points[:, 2] > options.min_depth_m)
    pixels = project_points(points[index], view.intrinsics)
    cols, rows = np.floor(pixels[:, 0] + 0.5).astype(np.int64), np.floor(pixels[:, 1] + 0.5).astype(np.int64)
    inside = (cols >= 0) & (cols < w) & (rows >= 0) & (rows < h)
    index, rows, cols = index[inside], rows[inside], cols[inside]
    z = points[index, 2]
    hidden = _hidden_by_scan(z, rows, cols, options)
    if view.depth_m is not None:
        measured = view.depth_m[rows, cols]
        known = np.isfinite(measured)
        limit = measured * (1.0 + options.depth_tolerance_fraction) + options.depth_tolerance_m
        hidden = np.where(known, z > limit, hidden)
    keep = ~hidden
    return index[keep], rows[keep], cols[keep]


def _hidden_by_scan(
    z: np.ndarray, rows: np.ndarray, cols: np.ndarray, options: PointLabelOptions
) -> np.ndarray:
    """Points farther than the nearest projected point of their cell by more than the tolerance."""
    if len(z) == 0:
        return np.zeros(0, dtype=bool)
    cell = options.zbuffer_cell_px
    keys = (rows // cell) * (int(cols.max()) // cell + 1) + cols // cell
    nearest = np.full(int(keys.max()) + 1, np.inf)
    np.minimum.at(nearest, keys, z)
    limit = nearest[keys] * (1.0 + options.zbuffer_tolerance_fraction) + options.depth_tolerance_m
    return z > limit

"""Pinhole camera intrinsics and depth back-projection (OpenCV optical convention).

Optical frame: x right, y down, z forward. Pixel ``(u, v)`` = (column, row); integer coordinates
are pixel centres, as in OpenCV and ROS ``CameraInfo``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from otas_logs.errors import ShapeError

__all__ = ["CameraIntrinsics", "backproject_depth", "pixel_rays"]


@dataclass(frozen=True)
class CameraIntrinsics:
    """Intrinsics of one camera stream, as in ``sensor_msgs/CameraInfo``."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion_model: str = "plumb_bob"
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)

    def problem(self) -> str | None:
        """Why frames cannot be projected with these intrinsics (an empty size, a zero, negative or
        non-finite K, non-finite distortion), or None when they can."""
        if self.width <= 0 or self.height <= 0:
            return f"image size {self.width}x{self.height} is empty"
        k = f"K has fx={self.fx:g}, fy={self.fy:g}, cx={self.cx:g}, cy={self.cy:g}"
        if not all(math.isfinite(v) for v in (self.fx, self.fy, self.cx, self.cy)):
            return f"{k}: not finite"
        if self.fx <= 0 or self.fy <= 0:
            return f"{k}: focal lengths must be positive"
        if not all(math.isfinite(v) for v in self.distortion):
            return f"distortion D = {list(self.distortion)} is not finite"
        return None

    @property
    def k(self) -> np.ndarray:
        """The 3x3 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def p(self) -> np.ndarray:
        """The 3x4 projection matrix of an unrectified monocular camera, ``[K | 0]``."""
        return np.hstack([self.k, np.zeros((3, 1))])


def pixel_rays(intrinsics: CameraIntrinsics) -> np.ndarray:
    """Rays (H, W, 3) through every pixel centre with z = 1, so ``depth_m * ray`` is the point."""
    u = (np.arange(intrinsics.width, dtype=np.float64) - intrinsics.cx) / intrinsics.fx
    v = (np.arange(intrinsics.height, dtype=np.float64) - intrinsics.cy) / intrinsics.fy
    rays = np.ones((intrinsics.height, intrinsics.width, 3))
    rays[..., 0] = u[None, :]
    rays[..., 1] = v[:, None]
    return rays


def backproject_depth(depth_m: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    """Points in the camera frame (H, W, 3) from z-depth (H, W) in metres; NaN stays NaN.

    Args:
        depth_m: Z-depth (H, W) in metres, in the camera's optical frame.
        intrinsics: The camera's intrinsics, of the same size as ``depth_m``; no distortion is
            applied.

    Returns:
        The points (H, W, 3) float64 in metres, in the optical frame (x right, y down, z forward).

    Raises:
        ShapeError: When ``depth_m`` is not (height, width) of ``intrinsics``.
    """
    expected = (intrinsics.height, intrinsics.width)
    if depth_m.shape != expected:
        raise ShapeError("depth_m", f"(H, W) = {expected}", depth_m.shape)
    return pixel_rays(intrinsics) * np.asarray(depth_m, dtype=np.float64)[..., None]

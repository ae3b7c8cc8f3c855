"""Putting depth into the colour camera's pixel grid, and undistorting images (OpenCV)."""

from __future__ import annotations

import numpy as np

from otas_logs.errors import SchemaError
from otas_logs.geometry.camera import CameraIntrinsics, backproject_depth

__all__ = ["is_registered", "register_depth", "undistort_depth", "undistort_rgb", "undistorted"]


def is_registered(
    depth_intrinsics: CameraIntrinsics, color_intrinsics: CameraIntrinsics, color_from_depth: np.ndarray
) -> bool:
    """Same resolution and an identity extrinsic: the depth is already in the colour grid."""
    same_size = (depth_intrinsics.width, depth_intrinsics.height) == (
        color_intrinsics.width,
        color_intrinsics.height,
    )
    return same_size and np.allclose(color_from_depth, np.eye(4), atol=1e-9)


def register_depth(
    depth_m: np.ndarray,
    depth_intrinsics: CameraIntrinsics,
    color_intrinsics: CameraIntrinsics,
    color_from_depth: np.ndarray,
) -> np.ndarray:
    """Reproject depth (H_d, W_d) into the colour camera (H_c, W_c), nearest surface per pixel."""
    points = backproject_depth(depth_m, depth_intrinsics).reshape(-1, 3)
    points = points[np.isfinite(points[:, 2])]
    points = points @ color_from_depth[:3, :3].T + color_from_depth[:3, 3]
    points = points[points[:, 2] > 0]
    u = np.rint(color_intrinsics.fx * points[:, 0] / points[:, 2] + color_intrinsics.cx).astype(np.int64)
    v = np.rint(color_intrinsics.fy * points[:, 1] / points[:, 2] + color_intrinsics.cy).astype(np.int64)
    inside = (u >= 0) & (u < color_intrinsics.width) & (v >= 0) & (v < color_intrinsics.height)
    flat = np.full(color_intrinsics.width * color_intrinsics.height, np.inf)
    np.minimum.at(flat, v[inside] * color_intrinsics.width + u[inside], points[inside, 2])
    flat[~np.isfinite(flat)] = np.nan
    return flat.reshape(color_intrinsics.height, color_intrinsics.width).astype(np.float32)


# how many coefficients OpenCV's undistortion takes, per ROS distortion model
_COEFFICIENTS = {"equidistant": (4,), "plumb_bob": (4, 5, 8, 12, 14), "rational_polynomial": (8, 12, 14)}


def _maps(intrinsics: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray]:
    import cv2  # noqa: PLC0415

    model, d = intrinsics.distortion_model, np.asarray(intrinsics.distortion, dtype=np.float64)
    if model not in _COEFFICIENTS:
        raise SchemaError(f"cannot undistort distortion model {model!r}")
    if len(d) not in _COEFFICIENTS[model]:
        counts = ", ".join(map(str, _COEFFICIENTS[model]))
        raise SchemaError(f"distortion model {model!r} with {len(d)} coefficients in D (expected: {counts})")
    k, size = intrinsics.k, (intrinsics.width, intrinsics.height)
    try:
        if model == "equidistant":
            return cv2.fisheye.initUndistortRectifyMap(k, d, np.eye(3), k, size, cv2.CV_32FC1)
        return cv2.initUndistortRectifyMap(k, d, np.eye(3), k, size, cv2.CV_32FC1)
    except cv2.error as err:  # OpenCV's message spans lines and names its own source file
        raise SchemaError(f"OpenCV cannot undistort with K and D of this camera info ({err.code})") from err


def undistorted(intrinsics: CameraIntrinsics) -> CameraIntrinsics:
    """The intrinsics of an undistorted image: the same K, no distortion."""
    return CameraIntrinsics(
        intrinsics.width, intrinsics.height, intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy,
        "plumb_bob", (0.0,) * 5,
    )  # fmt: skip


def undistort_rgb(rgb: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    import cv2  # noqa: PLC0415

    map_x, map_y = _maps(intrinsics)
    return cv2.remap(rgb, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)


def undistort_depth(depth_m: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    """Nearest-neighbour remap: interpolating depth across edges would invent surfaces."""
    import cv2  # noqa: PLC0415

    map_x, map_y = _maps(intrinsics)
    return cv2.remap(
        depth_m, map_x, map_y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan
    )

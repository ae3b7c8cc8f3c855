"""Rigid transforms, quaternions and pinhole camera geometry (pure numpy, float64)."""

from __future__ import annotations

from otas_logs.geometry.camera import CameraIntrinsics as CameraIntrinsics
from otas_logs.geometry.camera import backproject_depth as backproject_depth
from otas_logs.geometry.transforms import RigidTransform as RigidTransform
from otas_logs.geometry.transforms import interpolate_transform as interpolate_transform
from otas_logs.geometry.transforms import quat_from_rpy as quat_from_rpy
from otas_logs.geometry.transforms import quat_to_matrix as quat_to_matrix
from otas_logs.geometry.transforms import slerp as slerp

__all__ = [
    "CameraIntrinsics",
    "RigidTransform",
    "backproject_depth",
    "interpolate_transform",
    "quat_from_rpy",
    "quat_to_matrix",
    "slerp",
]

"""Quaternions (x, y, z, w order, as in ROS) and rigid transforms.

``RigidTransform`` maps points from a child frame into its parent frame, like a ROS
``TransformStamped`` from ``header.frame_id`` (parent) to ``child_frame_id``. Name variables
``parent_from_child``, e.g. ``odom_from_base``, so compositions read left to right.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "RigidTransform",
    "interpolate_transform",
    "quat_from_rpy",
    "quat_multiply",
    "quat_to_matrix",
    "slerp",
]

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


def quat_to_matrix(quat_xyzw: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of a quaternion (x, y, z, w); the quaternion is normalised first.

    Args:
        quat_xyzw: The quaternion (4,) in x, y, z, w order, not necessarily of unit length.

    Returns:
        The rotation matrix (3, 3) float64.
    """
    q = np.asarray(quat_xyzw, dtype=np.float64)
    # summed in one order, not by BLAS (whose kernels differ by CPU): the sample's poses are test data
    x, y, z, w = q / np.float64(math.sqrt(float(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)))
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(rotation: np.ndarray) -> np.ndarray:
    """Quaternion (x, y, z, w) with w >= 0 of a rotation matrix (3, 3)."""
    m = np.asarray(rotation, dtype=np.float64)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        q = [0.0, 0.0, 0.0, (m[k, j] - m[j, k]) / s]
        q[i] = s / 4
        q[j] = (m[j, i] + m[i, j]) / s
        q[k] = (m[k, i] + m[i, k]) / s
    quat = np.array(q)
    quat /= np.linalg.norm(quat)
    return -quat if quat[3] < 0 else quat


def quat_multiply(a_xyzw: np.ndarray, b_xyzw: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` (apply ``b`` first, then ``a``)."""
    ax, ay, az, aw = a_xyzw
    bx, by, bz, bw = b_xyzw
    return np.array(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    )


def quat_from_rpy(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Quaternion of ROS fixed-axis roll, pitch, yaw: ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``.

    Args:
        roll_rad: Rotation about x, in radians.
        pitch_rad: Rotation about y, in radians.
        yaw_rad: Rotation about z, in radians.

    Returns:
        The unit quaternion (4,) in x, y, z, w order.
    """
    cr, sr = np.cos(roll_rad / 2), np.sin(roll_rad / 2)
    cp, sp = np.cos(pitch_rad / 2), np.sin(pitch_rad / 2)
    cy, sy = np.cos(yaw_rad / 2), np.sin(yaw_rad / 2)
    return np.array(
        [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ]
    )


def slerp(q0_xyzw: np.ndarray, q1_xyzw: np.ndarray, alpha: float) -> np.ndarray:
    """Spherical linear interpolation along the shorter arc; ``alpha`` in [0, 1].

    Args:
        q0_xyzw: The quaternion at ``alpha`` 0, x, y, z, w order (normalised first).
        q1_xyzw: The quaternion at ``alpha`` 1, x, y, z, w order (normalised first).
        alpha: Where between them, 0 to 1.

    Returns:
        The unit quaternion (4,) in x, y, z, w order.
    """
    q0 = np.asarray(q0_xyzw, dtype=np.float64) / np.linalg.norm(q0_xyzw)
    q1 = np.asarray(q1_xyzw, dtype=np.float64) / np.linalg.norm(q1_xyzw)
    dot = float(np.dot(q0, q1))
    if dot < 0.0:  # q and -q are the same rotation; take the short way round
        q1, dot = -q1, -dot
    if dot > 0.9995:  # nearly parallel: lerp is exact to rounding and avoids dividing by ~0
        q = q0 + alpha * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = np.arccos(dot)
    sin_theta = np.sin(theta)
    return (np.sin((1 - alpha) * theta) * q0 + np.sin(alpha * theta) * q1) / sin_theta


@dataclass(frozen=True)
class RigidTransform:
    """A rotation and translation mapping child-frame points into the parent frame."""

    translation_m: Vec3 = (0.0, 0.0, 0.0)
    rotation_xyzw: Quat = (0.0, 0.0, 0.0, 1.0)

    @classmethod
    def from_matrix(cls, parent_from_child: np.ndarray) -> RigidTransform:
        m = np.asarray(parent_from_child, dtype=np.float64)
        quat = matrix_to_quat(m[:3, :3])
        return cls(_vec3(m[:3, 3]), _quat(quat))

    def matrix(self) -> np.ndarray:
        """The homogeneous 4x4 ``parent_from_child`` matrix (float64)."""
        out = np.eye(4)
        out[:3, :3] = quat_to_matrix(np.asarray(self.rotation_xyzw))
        out[:3, 3] = self.translation_m
        return out

    def compose(self, child_from_grandchild: RigidTransform) -> RigidTransform:
        """``self @ other``: the transform from the other's child into this one's parent."""
        rotation = quat_to_matrix(np.asarray(self.rotation_xyzw))
        translation = rotation @ np.asarray(child_from_grandchild.translation_m)
        translation += np.asarray(self.translation_m)
        quat = quat_multiply(np.asarray(self.rotation_xyzw), np.asarray(child_from_grandchild.rotation_xyzw))
        return RigidTransform(_vec3(translation), _quat(quat / np.linalg.norm(quat)))

    def problem(self) -> str | None:
        """Why the transform cannot be used (NaN or inf, a zero quaternion), or None when it can.

        A zero quaternion has no rotation to normalise to; NaN would spread to every pose
        composed with it."""
        if not all(math.isfinite(v) for v in self.translation_m):
            return f"translation {_text(self.translation_m)} is not finite"
        if not all(math.isfinite(v) for v in self.rotation_xyzw):
            return f"quaternion {_text(self.rotation_xyzw)} is not finite"
        if math.hypot(*self.rotation_xyzw) < 1e-9:
            return f"quaternion {_text(self.rotation_xyzw)} has zero length"
        return None

    def inverse(self) -> RigidTransform:
        rotation_t = quat_to_matrix(np.asarray(self.rotation_xyzw)).T
        x, y, z, w = self.rotation_xyzw
        return RigidTransform(_vec3(-rotation_t @ np.asarray(self.translation_m)), (-x, -y, -z, w))


def interpolate_transform(a: RigidTransform, b: RigidTransform, alpha: float) -> RigidTransform:
    """Linear interpolation of translation and slerp of rotation, ``alpha`` in [0, 1].

    Args:
        a: The transform at ``alpha`` 0.
        b: The transform at ``alpha`` 1, between the same parent and child frames as ``a``.
        alpha: Where between them, 0 to 1.

    Returns:
        The interpolated transform.
    """
    ta, tb = np.asarray(a.translation_m), np.asarray(b.translation_m)
    translation = ta + alpha * (tb - ta)
    quat = slerp(np.asarray(a.rotation_xyzw), np.asarray(b.rotation_xyzw), alpha)
    return RigidTransform(_vec3(translation), _quat(quat))


def _vec3(values: np.ndarray) -> Vec3:
    return (float(values[0]), float(values[1]), float(values[2]))


def _text(values: tuple[float, ...]) -> str:
    return "(" + ", ".join(f"{v:g}" for v in values) + ")"


def _quat(values: np.ndarray) -> Quat:
    return (float(values[0]), float(values[1]), float(values[2]), float(values[3]))

from __future__ import annotations

import numpy as np
import pytest

from otas_logs.geometry.series import ExtrapolationError, TransformSeries
from otas_logs.geometry.transforms import (
    RigidTransform,
    interpolate_transform,
    matrix_to_quat,
    quat_from_rpy,
    quat_to_matrix,
    slerp,
)


def _random_transform(rng: np.random.Generator) -> RigidTransform:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return RigidTransform(tuple(rng.normal(size=3)), tuple(q))


def test_rpy_matches_fixed_axis_rotations():
    roll, pitch, yaw = 0.1, -0.4, 2.0
    rx = np.array([[1, 0, 0], [0, np.cos(roll), -np.sin(roll)], [0, np.sin(roll), np.cos(roll)]])
    ry = np.array([[np.cos(pitch), 0, np.sin(pitch)], [0, 1, 0], [-np.sin(pitch), 0, np.cos(pitch)]])
    rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    np.testing.assert_allclose(quat_to_matrix(quat_from_rpy(roll, pitch, yaw)), rz @ ry @ rx, atol=1e-12)


def test_optical_frame_quaternion_maps_axes():
    # camera_link x forward, y left, z up; optical z forward, x right, y down
    r = quat_to_matrix(np.array([-0.5, 0.5, -0.5, 0.5]))
    np.testing.assert_allclose(r @ [0, 0, 1], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(r @ [1, 0, 0], [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(r @ [0, 1, 0], [0, 0, -1], atol=1e-12)


def test_matrix_quaternion_roundtrip_covers_all_branches():
    rng = np.random.default_rng(0)
    for _ in range(200):
        t = _random_transform(rng)
        q = matrix_to_quat(quat_to_matrix(np.asarray(t.rotation_xyzw)))
        np.testing.assert_allclose(quat_to_matrix(q), t.matrix()[:3, :3], atol=1e-12)
    # 180-degree turns have a zero trace: the non-trace branches
    for axis in np.eye(3):
        r = 2 * np.outer(axis, axis) - np.eye(3)
        np.testing.assert_allclose(quat_to_matrix(matrix_to_quat(r)), r, atol=1e-12)


def test_compose_and_inverse_match_matrices():
    rng = np.random.default_rng(1)
    a, b = _random_transform(rng), _random_transform(rng)
    np.testing.assert_allclose(a.compose(b).matrix(), a.matrix() @ b.matrix(), atol=1e-12)
    np.testing.assert_allclose(a.inverse().matrix(), np.linalg.inv(a.matrix()), atol=1e-12)
    np.testing.assert_allclose(RigidTransform.from_matrix(a.matrix()).matrix(), a.matrix(), atol=1e-12)


def test_slerp_endpoints_midpoint_and_short_arc():
    q0 = quat_from_rpy(0, 0, 0.0)
    q1 = quat_from_rpy(0, 0, 1.0)
    np.testing.assert_allclose(slerp(q0, q1, 0.0), q0, atol=1e-12)
    np.testing.assert_allclose(slerp(q0, q1, 1.0), q1, atol=1e-12)
    np.testing.assert_allclose(
        quat_to_matrix(slerp(q0, q1, 0.25)), quat_to_matrix(quat_from_rpy(0, 0, 0.25)), atol=1e-12
    )
    # -q1 is the same rotation: interpolation must still take the short way
    np.testing.assert_allclose(
        quat_to_matrix(slerp(q0, -q1, 0.5)), quat_to_matrix(quat_from_rpy(0, 0, 0.5)), atol=1e-12
    )


def test_interpolate_transform_is_linear_in_translation():
    a = RigidTransform((0.0, 0.0, 0.0), tuple(quat_from_rpy(0, 0, 0)))
    b = RigidTransform((2.0, -4.0, 1.0), tuple(quat_from_rpy(0, 0.6, 0)))
    mid = interpolate_transform(a, b, 0.5)
    assert mid.translation_m == pytest.approx((1.0, -2.0, 0.5))
    np.testing.assert_allclose(
        quat_to_matrix(np.asarray(mid.rotation_xyzw)), quat_to_matrix(quat_from_rpy(0, 0.3, 0)), atol=1e-12
    )


def test_series_interpolates_and_refuses_to_extrapolate():
    a = RigidTransform((0.0, 0.0, 0.0))
    b = RigidTransform((1.0, 0.0, 0.0))
    series = TransformSeries.from_samples("odom", "base_link", [(200, b), (100, a)])
    assert series.at(150).translation_m == pytest.approx((0.5, 0.0, 0.0))
    assert series.at(200) == b
    assert series.at(205, tolerance_ns=10) == b
    with pytest.raises(ExtrapolationError, match="odom -> base_link"):
        series.at(300)
    with pytest.raises(ExtrapolationError):
        series.at(50, tolerance_ns=10)

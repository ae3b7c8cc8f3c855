from __future__ import annotations

import numpy as np
import pytest

from otas_logs.errors import ShapeError
from otas_logs.geometry.camera import CameraIntrinsics, backproject_depth


def test_backproject_inverts_projection():
    intr = CameraIntrinsics(8, 6, fx=5.0, fy=4.0, cx=3.5, cy=2.5)
    depth = np.full((6, 8), 2.0)
    depth[0, 0] = np.nan
    points = backproject_depth(depth, intr)
    assert points.shape == (6, 8, 3)
    u = intr.fx * points[..., 0] / points[..., 2] + intr.cx
    v = intr.fy * points[..., 1] / points[..., 2] + intr.cy
    np.testing.assert_allclose(u[1:, 1:], np.arange(8)[None, 1:].repeat(5, 0))
    np.testing.assert_allclose(v[1:, 1:], np.arange(6)[1:, None].repeat(7, 1))
    assert np.isnan(points[0, 0]).all()
    np.testing.assert_allclose(points[..., 2][1:], 2.0)


def test_backproject_checks_shape():
    intr = CameraIntrinsics(8, 6, fx=5.0, fy=4.0, cx=3.5, cy=2.5)
    with pytest.raises(ShapeError, match=r"depth_m: expected shape"):
        backproject_depth(np.zeros((8, 6)), intr)


def test_projection_matrices():
    intr = CameraIntrinsics(8, 6, fx=5.0, fy=4.0, cx=3.5, cy=2.5)
    assert intr.k[0, 2] == 3.5 and intr.k[1, 1] == 4.0
    assert intr.p.shape == (3, 4) and np.all(intr.p[:, 3] == 0)

"""Per-cell median depth, mean colour and world points against brute-force numpy references."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from otas_logs.errors import ShapeError
from otas_logs.stages.cells import cell_geometry, cell_index, cell_mean, cell_median


def _cell_of(r, size, d):
    return min(int(np.floor((r + 0.5) * d / size)), d - 1)


def _brute_cells(height, width, d):
    """(d * d) lists of (row, col) pixels per row-major cell, by the pixel-centre rule."""
    cells = [[] for _ in range(d * d)]
    for r in range(height):
        for c in range(width):
            cells[_cell_of(r, height, d) * d + _cell_of(c, width, d)].append((r, c))
    return cells


def test_cell_index_follows_the_pixel_centre_rule_with_uneven_cells():
    height, width, d = 45, 70, 8
    index = cell_index(height, width, d).numpy()
    for cell, pixels in enumerate(_brute_cells(height, width, d)):
        rows, cols = zip(*pixels, strict=True)
        assert (index[list(rows), list(cols)] == cell).all()
    assert np.bincount(index.ravel(), minlength=d * d).min() >= 5 * 8


def test_cell_median_matches_numpy_nanmedian_per_cell():
    rng = np.random.default_rng(0)
    batch, height, width, d = 2, 45, 70, 8
    values = rng.uniform(0.5, 9.0, size=(batch, height, width)).astype(np.float32)
    values[rng.random(values.shape) < 0.3] = np.nan
    values[0, :6, :9] = np.nan  # cell (0, 0) of the first image has no valid pixel
    values[1, 10:17, 20:28] = 2.5  # ties inside one cell
    ours = cell_median(torch.from_numpy(values), d).numpy()
    for b in range(batch):
        for cell, pixels in enumerate(_brute_cells(height, width, d)):
            rows, cols = zip(*pixels, strict=True)
            chunk = values[b, list(rows), list(cols)]
            expected = np.nanmedian(chunk) if np.isfinite(chunk).any() else np.nan
            np.testing.assert_allclose(ours[b, cell], expected, rtol=1e-6, equal_nan=True)
    assert np.isnan(ours[0, 0])


def test_cell_median_ignores_inf_and_is_all_nan_without_valid_values():
    values = torch.full((1, 4, 4), float("nan"))
    assert torch.isnan(cell_median(values, 2)).all()
    values[0, 0, 0], values[0, 0, 1], values[0, 1, 0] = 3.0, float("inf"), 1.0
    assert cell_median(values, 2)[0, 0] == 2.0  # even count: mean of the two middle ones


def test_cell_mean_matches_brute_force_mean_per_cell():
    rng = np.random.default_rng(1)
    batch, height, width, d = 2, 45, 70, 8
    values = rng.integers(0, 256, size=(batch, height, width, 3)).astype(np.uint8)
    ours = cell_mean(torch.from_numpy(values), d).numpy()
    assert ours.shape == (batch, d * d, 3)
    for cell, pixels in enumerate(_brute_cells(height, width, d)):
        rows, cols = zip(*pixels, strict=True)
        expected = values[:, list(rows), list(cols)].astype(np.float64).mean(1)
        np.testing.assert_allclose(ours[:, cell], expected, rtol=1e-5)


def _plane(batch=1, height=45, width=70, depth=4.0):
    depth_m = torch.full((batch, height, width), depth)
    rgb = torch.full((batch, height, width, 3), 7, dtype=torch.uint8)
    k = torch.tensor([[50.0, 0.0, 33.0], [0.0, 60.0, 21.0], [0.0, 0.0, 1.0]]).expand(batch, 3, 3)
    return depth_m, rgb, k


def _analytic_camera_points(height, width, d, k, z):
    j, i = np.meshgrid(np.arange(d), np.arange(d))  # row-major: i is the row of the cell
    u = (j.ravel() + 0.5) * width / d - 0.5
    v = (i.ravel() + 0.5) * height / d - 0.5
    return np.stack([(u - k[0, 2]) / k[0, 0] * z, (v - k[1, 2]) / k[1, 1] * z, np.full(u.shape, z)], -1)


def test_cell_geometry_back_projects_cell_centres_of_a_plane():
    depth_m, rgb, k = _plane()
    geometry = cell_geometry(depth_m, rgb, k, torch.eye(4)[None], 8, max_depth_m=10.0)
    assert geometry.valid.all()
    expected = _analytic_camera_points(45, 70, 8, k[0].numpy(), 4.0)
    np.testing.assert_allclose(geometry.points_world_m[0].numpy(), expected, atol=1e-5)
    assert (geometry.colors_rgb == 7.0).all()


def test_cell_geometry_applies_the_camera_pose():
    depth_m, rgb, k = _plane(batch=2)
    rotation = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # 90 degrees about z
    translation = torch.tensor([1.0, -2.0, 0.5])
    poses = torch.eye(4).repeat(2, 1, 1)
    poses[1, :3, :3], poses[1, :3, 3] = rotation, translation
    geometry = cell_geometry(depth_m, rgb, k, poses, 4, max_depth_m=10.0)
    camera = _analytic_camera_points(45, 70, 4, k[0].numpy(), 4.0)
    expected = camera @ rotation.numpy().T + translation.numpy()
    np.testing.assert_allclose(geometry.points_world_m[0].numpy(), camera, atol=1e-5)
    np.testing.assert_allclose(geometry.points_world_m[1].numpy(), expected, atol=1e-5)


def test_cell_geometry_rejects_far_zero_and_nan_depth():
    depth_m, rgb, k = _plane(height=8, width=8)
    depth_m[0, :4, :4] = 12.0  # beyond max_depth_m
    depth_m[0, :4, 4:] = 0.0
    depth_m[0, 4:, :4] = float("nan")
    depth_m[0, 4:, 4:] = torch.tensor([[float("inf"), -1.0], [10.0, 5.0]]).repeat(2, 2)
    geometry = cell_geometry(depth_m, rgb, k, torch.eye(4)[None], 2, max_depth_m=10.0)
    assert geometry.valid.tolist() == [[False, False, False, True]]
    assert geometry.points_world_m[0, 3, 2] == pytest.approx(7.5)  # median of 10 and 5; 10 is not too far


def test_the_reference_rule_reads_each_cells_top_left_pixel_along_the_ray_of_its_centre_pixel():
    """spatial.cell_depth = "reference": 45 x 70 px, d = 8: cell (i, j) reads depth pixel
    (floor(i * 45 / 8), floor(j * 70 / 8)) (torch's nearest resize), its ray goes through pixel
    (int((j + 0.5) * 70 / 8), int((i + 0.5) * 45 / 8)), and depth 0 is a point at the camera."""
    height, width, d = 45, 70, 8
    rows, cols = np.meshgrid(np.arange(height), np.arange(width), indexing="ij")
    depth = torch.from_numpy((2.0 + rows * 0.01 + cols * 0.001).astype(np.float32))[None]
    depth[0, 0, 0] = 0.0  # cell (0, 0) reads this pixel
    rgb = torch.zeros(1, height, width, 3, dtype=torch.uint8)
    k = torch.tensor([[[60.0, 0.0, 33.0], [0.0, 55.0, 21.0], [0.0, 0.0, 1.0]]])
    geometry = cell_geometry(depth, rgb, k, torch.eye(4)[None], d, max_depth_m=10.0, rule="reference")
    assert geometry.valid.all()
    points = geometry.points_world_m[0].numpy().reshape(d, d, 3)
    for i, j in [(0, 1), (3, 5), (7, 7)]:
        z = 2.0 + (i * height // d) * 0.01 + (j * width // d) * 0.001
        u, v = int((j + 0.5) * width / d), int((i + 0.5) * height / d)
        expected = [(u - 33.0) / 60.0 * z, (v - 21.0) / 55.0 * z, z]
        np.testing.assert_allclose(points[i, j], expected, rtol=1e-6)
    assert points[0, 0].tolist() == [0.0, 0.0, 0.0]  # kept: the reference drops only NaN points
    median = cell_geometry(depth, rgb, k, torch.eye(4)[None], d, max_depth_m=10.0)
    assert not np.allclose(median.points_world_m[0].numpy(), geometry.points_world_m[0].numpy(), atol=1e-3)


def test_the_reference_rule_drops_nan_and_far_depth_only():
    depth_m, rgb, k = _plane(height=8, width=8)
    depth_m[0, 0, 0] = 12.0  # beyond max_depth_m: inf, a point at infinity, dropped
    depth_m[0, 0, 4] = float("nan")
    depth_m[0, 4, 0] = -1.0  # kept, as the reference keeps it
    geometry = cell_geometry(depth_m, rgb, k, torch.eye(4)[None], 2, max_depth_m=10.0, rule="reference")
    assert geometry.valid.tolist() == [[False, False, True, True]]
    assert geometry.points_world_m[0, 2, 2] == pytest.approx(-1.0)


def test_shape_errors():
    depth_m, rgb, k = _plane()
    pose = torch.eye(4)[None]
    with pytest.raises(ShapeError):
        cell_median(depth_m[0], 4)
    with pytest.raises(ShapeError):
        cell_mean(depth_m, 4)
    with pytest.raises(ShapeError):
        cell_geometry(depth_m, rgb[..., :2], k, pose, 4, max_depth_m=10.0)
    with pytest.raises(ShapeError):
        cell_geometry(depth_m, rgb[:, 1:], k, pose, 4, max_depth_m=10.0)
    with pytest.raises(ShapeError):
        cell_geometry(depth_m, rgb, k[0], pose, 4, max_depth_m=10.0)
    with pytest.raises(ShapeError):
        cell_geometry(depth_m, rgb, k, pose[:, :3], 4, max_depth_m=10.0)

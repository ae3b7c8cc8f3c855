"""Voxel keys, scatter-mean and the windowed voxel grid against brute-force numpy references."""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import pytest
import torch

from otas_logs.errors import ShapeError
from otas_logs.stages.voxels import VoxelGrid, pack_voxel_keys, unpack_voxel_keys


def test_pack_unpack_round_trip_with_negative_and_extreme_indices():
    limit = (1 << 20) - 1
    index = torch.tensor([[0, 0, 0], [-1, 2, -3], [limit, -limit - 1, 7], [-limit - 1, limit, -limit - 1]])
    keys = pack_voxel_keys((index.double() + 0.5) * 0.5, 0.5)
    assert keys.dtype == torch.int64
    assert keys.unique().numel() == len(index)
    assert torch.equal(unpack_voxel_keys(keys), index)


def test_pack_uses_floor_per_axis():
    points = torch.tensor([[-0.01, 0.0, 0.49], [0.5, -0.5, -0.51], [1.24, -1.0, 0.999]])
    index = unpack_voxel_keys(pack_voxel_keys(points, 0.5))
    assert index.tolist() == [[-1, 0, 0], [1, -1, -2], [2, -2, 1]]


def test_points_beyond_the_packable_range_raise():
    edge = (1 << 20) * 0.5
    pack_voxel_keys(torch.tensor([[edge - 0.1, -edge, 0.0]]), 0.5)  # the last voxels still pack
    for point in ([edge, 0.0, 0.0], [0.0, -edge - 0.1, 0.0], [0.0, 0.0, 1e9]):
        with pytest.raises(ValueError, match="cannot be voxelised"):
            pack_voxel_keys(torch.tensor([point]), 0.5)


def test_pack_rejects_wrong_shapes():
    with pytest.raises(ShapeError):
        pack_voxel_keys(torch.zeros(5, 2), 0.5)
    with pytest.raises(ShapeError):
        pack_voxel_keys(torch.zeros(3), 0.5)


def _cloud(seed, m=3000, e=8):
    rng = np.random.default_rng(seed)
    points = rng.uniform(-1.0, 1.0, size=(m, 3))  # eight 1 m voxels, four of them negative
    features = rng.normal(size=(m, e)).astype(np.float32)
    colors = rng.integers(0, 256, size=(m, 3)).astype(np.float32)
    return torch.from_numpy(points).float(), torch.from_numpy(features), torch.from_numpy(colors)


def _brute_groups(keys, rows):
    groups = defaultdict(list)
    for key, row in zip(keys.tolist(), rows.numpy().astype(np.float64), strict=True):
        groups[key].append(row)
    return {key: np.mean(group, 0) for key, group in groups.items()}, {k: len(g) for k, g in groups.items()}


def _grid(points, features, colors, windows, position="centre"):
    grid = VoxelGrid(1.0, features.shape[1])
    for chunk in np.array_split(np.arange(len(points)), windows):
        grid.add(points[chunk], features[chunk], colors[chunk])
    return grid.finish(position)


def test_windowed_grid_equals_one_add_and_brute_force():
    points, features, colors = _cloud(1)
    single, windowed = _grid(points, features, colors, 1), _grid(points, features, colors, 7)
    assert torch.equal(single.keys, windowed.keys)
    assert torch.equal(single.counts, windowed.counts)
    assert torch.equal(single.colors_rgb, windowed.colors_rgb)
    torch.testing.assert_close(single.features, windowed.features)
    assert torch.equal(single.points_m, windowed.points_m)

    keys = pack_voxel_keys(points, 1.0)
    mean_features, counts = _brute_groups(keys, features)
    mean_colors, _ = _brute_groups(keys, colors)
    order = windowed.keys.tolist()
    assert order == sorted(mean_features) and len(windowed) == len(order)
    assert windowed.counts.tolist() == [counts[k] for k in order]
    expected = np.array([mean_features[k] for k in order])
    expected /= np.linalg.norm(expected, axis=1, keepdims=True)
    np.testing.assert_allclose(windowed.features.numpy(), expected, atol=1e-5)
    np.testing.assert_array_equal(windowed.colors_rgb.numpy(), np.round([mean_colors[k] for k in order]))
    assert windowed.colors_rgb.dtype == torch.uint8
    centres = (unpack_voxel_keys(windowed.keys).double() + 0.5) * 1.0
    torch.testing.assert_close(windowed.points_m, centres.float())
    assert centres.min() == -0.5 and centres.max() == 0.5
    centroids = _grid(points, features, colors, 7, "centroid")
    mean_points, _ = _brute_groups(keys, points.double())
    np.testing.assert_allclose(centroids.points_m.numpy(), [mean_points[k] for k in order], atol=1e-6)


def test_grid_skips_empty_windows_and_finishes_empty():
    grid = VoxelGrid(0.25, 4)
    grid.add(torch.zeros(0, 3), torch.zeros(0, 4), torch.zeros(0, 3))
    assert len(grid) == 0 and len(grid.finish()) == 0
    grid.add(
        torch.tensor([[0.1, -0.1, 0.3]]), torch.tensor([[3.0, 0.0, 4.0, 0.0]]), torch.tensor([[1.0, 2, 3]])
    )
    voxels = grid.finish("centre")
    assert voxels.points_m.tolist() == [[0.125, -0.125, 0.375]]
    torch.testing.assert_close(voxels.features, torch.tensor([[0.6, 0.0, 0.8, 0.0]]))


def test_grid_rejects_bad_arguments():
    with pytest.raises(ValueError, match="positive"):
        VoxelGrid(0.0, 4)
    grid = VoxelGrid(0.5, 4)
    with pytest.raises(ShapeError):
        grid.add(torch.zeros(5, 3), torch.zeros(4, 4), torch.zeros(5, 3))
    with pytest.raises(ShapeError):
        grid.add(torch.zeros(5, 3), torch.zeros(5, 4), torch.zeros(5, 4))
    with pytest.raises(ShapeError):
        grid.add(torch.zeros(5, 2), torch.zeros(5, 4), torch.zeros(5, 2))
    with pytest.raises(ValueError, match="cannot be voxelised"):
        grid.add(torch.tensor([[1e7, 0.0, 0.0]]), torch.zeros(1, 4), torch.zeros(1, 3))
    assert len(grid) == 0


def test_grid_rejects_features_of_the_wrong_width():
    grid = VoxelGrid(0.5, 4)
    with pytest.raises(ShapeError):
        grid.add(torch.zeros(5, 3), torch.zeros(5, 3), torch.zeros(5, 3))


def test_the_reference_grid_starts_at_the_first_windows_minimum_corner():
    """Open3D's voxel_down_sample_and_trace(v, min_bound, ...): voxel floor((p - min_bound) / v),
    each voxel's point the centroid of its members."""
    points = torch.tensor([[0.3, 1.2, -0.4], [0.5, 1.3, -0.3], [1.1, 1.2, -0.4], [0.3, 2.0, 0.5]])
    features = torch.eye(4)
    grid = VoxelGrid(0.5, 4, origin="min_bound")
    grid.add(points, features, torch.zeros(4, 3))
    assert grid.origin_m == pytest.approx((0.3, 1.2, -0.4))
    grid.add(torch.tensor([[0.0, 1.0, -1.0]]), torch.eye(4)[:1], torch.zeros(1, 3))  # a later window
    voxels = grid.finish("centroid")
    # (0.3, 1.2, -0.4) and (0.5, 1.3, -0.3) share voxel (0, 0, 0); (1.1, ...) is (1, 0, 0);
    # (0.3, 2.0, 0.5) is (0, 1, 1); the later point lands below the corner, at (-1, -1, -2)
    assert sorted(map(tuple, voxels.indices.tolist())) == [(-1, -1, -2), (0, 0, 0), (0, 1, 1), (1, 0, 0)]
    first = voxels.indices.tolist().index([0, 0, 0])
    assert voxels.points_m[first].tolist() == pytest.approx([0.4, 1.25, -0.35])
    assert int(voxels.counts[first]) == 2
    centres = grid.finish("centre")
    assert centres.points_m[first].tolist() == pytest.approx([0.55, 1.45, -0.15])  # corner + 0.25 m
    world = VoxelGrid(0.5, 4)
    world.add(points, features, torch.zeros(4, 3))
    assert world.finish().origin_m == (0.0, 0.0, 0.0)
    assert sorted(map(tuple, world.finish().indices.tolist())) == [
        (0, 2, -1),
        (0, 4, 1),
        (1, 2, -1),
        (2, 2, -1),
    ]
    with pytest.raises(ValueError, match="origin"):
        VoxelGrid(0.5, 4, origin="centre")
    with pytest.raises(ValueError, match="position"):
        world.finish("middle")

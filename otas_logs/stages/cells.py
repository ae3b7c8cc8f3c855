"""Per-cell geometry of a keyframe (OTAS Spatial): the d x d cells' depth, mean colour and world points.

Cell ``(i, j)`` holds the pixels whose centres fall in rows ``[i H/d, (i+1) H/d)`` and columns
``[j W/d, (j+1) W/d)`` (the grid the d x d feature maps are resampled to). Two rules
(``spatial.cell_depth``):

- ``median`` (the paper): the cell's point is its centre, ``((j + 0.5) W/d - 0.5, (i + 0.5) H/d -
  0.5)`` in OpenCV pixel coordinates, back-projected with the median of its valid depth pixels (0,
  NaN, inf and depth beyond the range are invalid; a cell without any is dropped);
- ``reference`` (the authors' code): the depth map resized to d x d by ``nearest`` (each cell reads
  its top-left pixel), the ray through pixel ``(int((j + 0.5) W/d), int((i + 0.5) H/d))``; depth
  beyond the range becomes inf, and only cells whose point is not finite are dropped (the reference
  drops NaN points; an infinite one would poison its PCA), so depth 0 is a point at the camera.

Either way the point moves to the world with ``world_from_camera``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from otas_logs.config.preset import CellDepth
from otas_logs.errors import ShapeError

__all__ = ["CellGeometry", "cell_geometry", "cell_index", "cell_mean", "cell_median"]


@dataclass(frozen=True)
class CellGeometry:
    """One batch of keyframes, cells flattened row-major (``N = d * d``)."""

    points_world_m: torch.Tensor  # (B, N, 3) float32; undefined where not valid
    valid: torch.Tensor  # (B, N) bool: the cell has valid depth
    colors_rgb: torch.Tensor  # (B, N, 3) float32 in 0..255, the cell's mean colour


def cell_index(height: int, width: int, d: int, device: torch.device | str = "cpu") -> torch.Tensor:
    """(H, W) int64: the row-major cell of every pixel."""
    rows = ((torch.arange(height, device=device) + 0.5) * d / height).long().clamp_max(d - 1)
    cols = ((torch.arange(width, device=device) + 0.5) * d / width).long().clamp_max(d - 1)
    return rows[:, None] * d + cols[None, :]


def cell_median(values: torch.Tensor, d: int) -> torch.Tensor:
    """(B, H, W) with NaN where invalid -> (B, d * d) median of each cell's valid values (the mean
    of the two middle ones for even counts, as numpy's), NaN for cells without any."""
    if values.ndim != 3:
        raise ShapeError("values", "(B, H, W)", tuple(values.shape))
    batch, height, width = values.shape
    cells = d * d
    index = cell_index(height, width, d, values.device).reshape(-1)
    flat = values.reshape(batch, -1).double()
    segment = (torch.arange(batch, device=values.device)[:, None] * cells + index[None, :]).reshape(-1)
    flat = flat.reshape(-1)
    keep = torch.isfinite(flat)
    segment, flat = segment[keep], flat[keep]
    if flat.numel() == 0:
        return torch.full((batch, cells), float("nan"), dtype=values.dtype, device=values.device)
    # one sort by (segment, value): segments spread apart by more than the value range
    low_value = flat.min()
    span = float((flat.max() - low_value).item()) + 1.0
    order = torch.argsort(segment.double() * span + (flat - low_value))
    flat = flat[order]
    counts = torch.bincount(segment, minlength=batch * cells)
    starts = torch.cumsum(counts, 0) - counts
    last = flat.numel() - 1
    low = (starts + (counts - 1).clamp_min(0) // 2).clamp_max(last)
    high = (starts + counts // 2).clamp_max(last)
    median = (flat[low] + flat[high]) / 2
    median = torch.where(counts > 0, median, torch.full_like(median, float("nan")))
    return median.reshape(batch, cells).to(values.dtype)


def cell_mean(values: torch.Tensor, d: int) -> torch.Tensor:
    """(B, H, W, C) -> (B, d * d, C) mean over each cell's pixels."""
    if values.ndim != 4:
        raise ShapeError("values", "(B, H, W, C)", tuple(values.shape))
    batch, height, width, channels = values.shape
    index = cell_index(height, width, d, values.device).reshape(-1)
    sums = torch.zeros(batch, d * d, channels, dtype=torch.float32, device=values.device)
    sums.index_add_(1, index, values.reshape(batch, -1, channels).float())
    counts = torch.bincount(index, minlength=d * d).clamp_min(1).to(sums.dtype)
    return sums / counts[None, :, None]


def cell_geometry(
    depth_m: torch.Tensor,
    rgb: torch.Tensor,
    camera_matrix: torch.Tensor,
    world_from_camera: torch.Tensor,
    d: int,
    *,
    max_depth_m: float,
    rule: CellDepth = "median",
) -> CellGeometry:
    """depth (B, H, W) metres, NaN invalid; rgb (B, H, W, 3) uint8; K (B, 3, 3); poses (B, 4, 4);
    ``rule``: the module's ``median`` or ``reference``."""
    if depth_m.ndim != 3 or rgb.shape[:3] != depth_m.shape or rgb.shape[-1] != 3:
        raise ShapeError("depth_m / rgb", "(B, H, W) and (B, H, W, 3)", (*depth_m.shape, *rgb.shape))
    batch, height, width = depth_m.shape
    if camera_matrix.shape != (batch, 3, 3) or world_from_camera.shape != (batch, 4, 4):
        raise ShapeError(
            "camera_matrix / world_from_camera",
            "(B, 3, 3) and (B, 4, 4)",
            (*camera_matrix.shape, *world_from_camera.shape),
        )
    if rule == "reference":
        u, v, z = _reference_rays(depth_m.float(), d, max_depth_m)
    elif rule == "median":
        depth = depth_m.float().clone()
        depth[~(depth > 0) | (depth > max_depth_m)] = float("nan")  # 0, negative, NaN, inf, too far
        cells = torch.arange(d, device=depth.device, dtype=torch.float64)
        u = ((cells + 0.5) * width / d - 0.5)[None, :].expand(d, d).reshape(-1)
        v = ((cells + 0.5) * height / d - 0.5)[:, None].expand(d, d).reshape(-1)
        z = cell_median(depth, d).double()  # (B, N)
    else:
        raise ValueError(f"spatial.cell_depth must be 'median' or 'reference', got {rule!r}")
    k = camera_matrix.double()
    x = (u[None] - k[:, 0, 2, None]) / k[:, 0, 0, None]
    y = (v[None] - k[:, 1, 2, None]) / k[:, 1, 1, None]
    camera = torch.stack([x * z, y * z, z.expand_as(x)], dim=-1)  # (B, N, 3)
    pose = world_from_camera.double()
    world = camera @ pose[:, :3, :3].transpose(1, 2) + pose[:, None, :3, 3]
    valid = torch.isfinite(world).all(-1)
    return CellGeometry(world.float(), valid, cell_mean(rgb, d))


def _reference_rays(depth_m: torch.Tensor, d: int, max_depth_m: float) -> tuple[torch.Tensor, ...]:
    """The reference's per-cell sampling: (N,) pixel columns and rows of the rays, (B, N) depth."""
    height, width = depth_m.shape[1:]
    depth = torch.where(depth_m > max_depth_m, torch.full_like(depth_m, float("inf")), depth_m)
    # its two nearest resizes (to d x d and back to H x W), then a read at the cells' centre pixels
    small = F.interpolate(depth[:, None], size=(d, d), mode="nearest")
    full = F.interpolate(small, size=(height, width), mode="nearest")[:, 0]
    cols = ((width / d) / 2 + (width / d) * np.arange(d)).astype(int)  # numpy float64, as it computes
    rows = ((height / d) / 2 + (height / d) * np.arange(d)).astype(int)
    u = torch.from_numpy(cols)[None, :].expand(d, d).reshape(-1).to(depth.device)
    v = torch.from_numpy(rows)[:, None].expand(d, d).reshape(-1).to(depth.device)
    return u.double(), v.double(), full[:, v, u].double()

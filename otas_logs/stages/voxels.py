"""The global voxel grid of OTAS Spatial: running sums fed window by window, vectorised scatter-mean.

A voxel is ``floor(point / voxel_size_m)`` per axis, packed into one int64 key. Every window adds
its points' language vectors, colours and counts to the sums of their voxels, so memory follows
the map, not the log. :meth:`VoxelGrid.finish` averages: features are the mean vector, then
L2-normalised; colours the mean colour; counts the number of points.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from otas_logs.errors import ShapeError

__all__ = ["VoxelGrid", "VoxelMap", "pack_voxel_keys", "scatter_mean", "unpack_voxel_keys"]

_BITS = 21  # per axis: +-2^20 voxels, +-524 km at 0.5 m
_OFFSET = 1 << (_BITS - 1)
_MASK = (1 << _BITS) - 1


@dataclass(frozen=True)
class VoxelMap:
    """V voxels, sorted by key; ``centers_m`` are voxel centres in the world frame."""

    voxel_size_m: float
    keys: torch.Tensor  # (V,) int64
    centers_m: torch.Tensor  # (V, 3) float32
    features: torch.Tensor  # (V, E) float32, L2-normalised
    colors_rgb: torch.Tensor  # (V, 3) uint8
    counts: torch.Tensor  # (V,) int64: points that fell in the voxel

    def __len__(self) -> int:
        return int(self.keys.numel())


def pack_voxel_keys(points_m: torch.Tensor, voxel_size_m: float) -> torch.Tensor:
    """(M, 3) world points -> (M,) int64 voxel keys."""
    if points_m.ndim != 2 or points_m.shape[1] != 3:
        raise ShapeError("points_m", "(M, 3)", tuple(points_m.shape))
    if not bool(torch.isfinite(points_m).all()):
        raise ValueError("points to voxelise must be finite (NaN or inf found)")
    index = torch.floor(points_m.double() / voxel_size_m).long()
    if bool(((index < -_OFFSET) | (index >= _OFFSET)).any()):
        raise ValueError(f"points beyond +-{_OFFSET * voxel_size_m:.0f} m cannot be voxelised")
    shifted = index + _OFFSET
    return (shifted[:, 0] << (2 * _BITS)) | (shifted[:, 1] << _BITS) | shifted[:, 2]


def unpack_voxel_keys(keys: torch.Tensor) -> torch.Tensor:
    """(V,) keys -> (V, 3) int64 voxel indices."""
    return torch.stack([(keys >> (2 * _BITS)) & _MASK, (keys >> _BITS) & _MASK, keys & _MASK], -1) - _OFFSET


def scatter_mean(values: torch.Tensor, keys: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(M, C) values grouped by (M,) keys -> (unique keys (U,), means (U, C), counts (U,))."""
    unique, inverse = torch.unique(keys, return_inverse=True)
    sums = torch.zeros(unique.numel(), values.shape[1], dtype=torch.float64, device=values.device)
    sums.index_add_(0, inverse, values.double())
    counts = torch.bincount(inverse, minlength=unique.numel())
    return unique, (sums / counts[:, None]).to(values.dtype), counts


class VoxelGrid:
    """Running per-voxel sums of features, colours and point counts."""

    def __init__(self, voxel_size_m: float, embed_dim: int, device: torch.device | str = "cpu") -> None:
        if not voxel_size_m > 0:
            raise ValueError(f"voxel size must be positive, got {voxel_size_m}")
        self.voxel_size_m = voxel_size_m
        self.keys = torch.zeros(0, dtype=torch.long, device=device)
        self.feature_sums = torch.zeros(0, embed_dim, dtype=torch.float64, device=device)
        self.color_sums = torch.zeros(0, 3, dtype=torch.float64, device=device)
        self.counts = torch.zeros(0, dtype=torch.long, device=device)

    def __len__(self) -> int:
        return int(self.keys.numel())

    def add(self, points_m: torch.Tensor, features: torch.Tensor, colors_rgb: torch.Tensor) -> None:
        """(M, 3) world points with their (M, E) vectors and (M, 3) colours (0..255)."""
        width = self.feature_sums.shape[1]
        if (
            features.ndim != 2
            or features.shape != (points_m.shape[0], width)
            or colors_rgb.shape != points_m.shape
        ):
            raise ShapeError(
                "features / colors_rgb",
                "(M, E) and (M, 3) for M points",
                (*features.shape, *colors_rgb.shape),
            )
        if points_m.shape[0] == 0:
            return
        keys = pack_voxel_keys(points_m, self.voxel_size_m)
        old = self.keys.numel()
        merged, inverse = torch.unique(torch.cat([self.keys, keys]), return_inverse=True)
        feature_sums = self._grow(self.feature_sums, merged.numel(), inverse[:old])
        color_sums = self._grow(self.color_sums, merged.numel(), inverse[:old])
        counts = torch.zeros(merged.numel(), dtype=torch.long, device=merged.device)
        counts.index_add_(0, inverse[:old], self.counts)
        new = inverse[old:]
        feature_sums.index_add_(0, new, features.double())
        color_sums.index_add_(0, new, colors_rgb.double())
        counts.index_add_(0, new, torch.ones_like(new))
        self.keys, self.feature_sums, self.color_sums, self.counts = merged, feature_sums, color_sums, counts

    @staticmethod
    def _grow(sums: torch.Tensor, size: int, where: torch.Tensor) -> torch.Tensor:
        out = torch.zeros(size, sums.shape[1], dtype=sums.dtype, device=sums.device)
        out.index_add_(0, where, sums)
        return out

    def finish(self) -> VoxelMap:
        counts = self.counts.clamp_min(1)
        features = F.normalize((self.feature_sums / counts[:, None]).float(), dim=-1)
        colors = (self.color_sums / counts[:, None]).round().clamp(0, 255).to(torch.uint8)
        centers = ((unpack_voxel_keys(self.keys).double() + 0.5) * self.voxel_size_m).float()
        return VoxelMap(self.voxel_size_m, self.keys.clone(), centers, features, colors, self.counts.clone())

"""The global voxel grid of OTAS Spatial: running sums fed window by window, vectorised scatter-mean.

A voxel is ``floor((point - origin) / voxel_size_m)`` per axis, packed into one int64 key. The
origin is the minimum corner of the first window's points (``min_bound``: the reference voxelises
with Open3D at the cloud's minimum bound, which this equals when one window holds every keyframe)
or the world origin (``world``). Every window adds its points' language vectors, positions,
colours and counts to the sums of their voxels, so memory follows the map, not the log.
:meth:`VoxelGrid.finish` averages: features are the mean vector, then L2-normalised; a voxel's point
is the centroid of its members (the reference) or its centre; colours the mean colour.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch

from otas_logs.config.preset import VoxelOrigin, VoxelPosition
from otas_logs.errors import ShapeError

__all__ = [
    "VoxelGrid",
    "VoxelMap",
    "pack_voxel_indices",
    "pack_voxel_keys",
    "unpack_voxel_keys",
    "voxel_indices",
]

_BITS = 21  # per axis: +-2^20 voxels, +-524 km at 0.5 m
_OFFSET = 1 << (_BITS - 1)
_MASK = (1 << _BITS) - 1


@dataclass(frozen=True)
class VoxelMap:
    """V voxels, sorted by key, in the world frame."""

    voxel_size_m: float
    origin_m: tuple[float, float, float]  # the grid's corner: voxel (0, 0, 0) starts here
    keys: torch.Tensor  # (V,) int64
    points_m: torch.Tensor  # (V, 3) float32: the centroid of each voxel's points, or its centre
    features: torch.Tensor  # (V, E) float32, L2-normalised
    colors_rgb: torch.Tensor  # (V, 3) uint8
    counts: torch.Tensor  # (V,) int64: points that fell in the voxel

    def __len__(self) -> int:
        return int(self.keys.numel())

    @property
    def indices(self) -> torch.Tensor:
        """(V, 3) int64 voxel indices."""
        return unpack_voxel_keys(self.keys)


def voxel_indices(
    points_m: torch.Tensor, voxel_size_m: float, origin_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
) -> torch.Tensor:
    """(M, 3) world points -> (M, 3) int64 voxel indices, in float64 as Open3D computes them."""
    if points_m.ndim != 2 or points_m.shape[1] != 3:
        raise ShapeError("points_m", "(M, 3)", tuple(points_m.shape))
    if not bool(torch.isfinite(points_m).all()):
        raise ValueError("points to voxelise must be finite (NaN or inf found)")
    origin = torch.tensor(origin_m, dtype=torch.float64, device=points_m.device)
    return torch.floor((points_m.double() - origin) / voxel_size_m).long()


def pack_voxel_indices(index: torch.Tensor) -> torch.Tensor:
    """(M, 3) int64 voxel indices -> (M,) int64 keys."""
    if bool(((index < -_OFFSET) | (index >= _OFFSET)).any()):
        raise ValueError(f"points beyond +-{_OFFSET} voxels of the grid's origin cannot be voxelised")
    shifted = index + _OFFSET
    return (shifted[:, 0] << (2 * _BITS)) | (shifted[:, 1] << _BITS) | shifted[:, 2]


def pack_voxel_keys(
    points_m: torch.Tensor, voxel_size_m: float, origin_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
) -> torch.Tensor:
    """(M, 3) world points -> (M,) int64 voxel keys."""
    return pack_voxel_indices(voxel_indices(points_m, voxel_size_m, origin_m))


def unpack_voxel_keys(keys: torch.Tensor) -> torch.Tensor:
    """(V,) keys -> (V, 3) int64 voxel indices."""
    return torch.stack([(keys >> (2 * _BITS)) & _MASK, (keys >> _BITS) & _MASK, keys & _MASK], -1) - _OFFSET


class VoxelGrid:
    """Running per-voxel sums of features, positions, colours and point counts."""

    def __init__(
        self,
        voxel_size_m: float,
        embed_dim: int,
        device: torch.device | str = "cpu",
        *,
        origin: VoxelOrigin = "world",
    ) -> None:
        if not voxel_size_m > 0:
            raise ValueError(f"voxel size must be positive, got {voxel_size_m}")
        if origin not in ("min_bound", "world"):
            raise ValueError(f"voxel origin must be 'min_bound' or 'world', got {origin!r}")
        self.voxel_size_m = voxel_size_m
        self.origin_mode = origin
        self.origin_m: tuple[float, float, float] | None = (0.0, 0.0, 0.0) if origin == "world" else None
        self.keys: torch.Tensor = torch.zeros(0, dtype=torch.long, device=device)
        # vectors summed in float32 (a map holds V x E of them; float64 would double the largest array)
        self.feature_sums: torch.Tensor = torch.zeros(0, embed_dim, dtype=torch.float32, device=device)
        self.point_sums: torch.Tensor = torch.zeros(0, 3, dtype=torch.float64, device=device)
        self.color_sums: torch.Tensor = torch.zeros(0, 3, dtype=torch.float64, device=device)
        self.counts: torch.Tensor = torch.zeros(0, dtype=torch.long, device=device)

    def __len__(self) -> int:
        return int(self.keys.numel())

    def add(self, points_m: torch.Tensor, features: torch.Tensor, colors_rgb: torch.Tensor) -> None:
        """(M, 3) world points with their (M, E) vectors and (M, 3) colours (0..255)."""
        self._check(points_m, features, colors_rgb)
        if points_m.shape[0] == 0:
            return
        if self.origin_m is None:  # min_bound: fixed by the first points the grid sees
            low = points_m.double().amin(0).tolist()
            self.origin_m = (low[0], low[1], low[2])
        slots = self.reserve(pack_voxel_keys(points_m, self.voxel_size_m, self.origin_m))
        self.accumulate(slots, points_m, features, colors_rgb)

    def reserve(self, keys: torch.Tensor, check: Callable[[int], None] | None = None) -> torch.Tensor:
        """Make room for the voxels of (M,) keys, growing the sums once; -> (M,) their slots, valid
        until the next :meth:`reserve` (the one a joint window makes for all its points).
        ``check`` is told the grown voxel count before anything is allocated (and may refuse it)."""
        old = self.keys.numel()
        merged, inverse = torch.unique(torch.cat([self.keys, keys]), return_inverse=True)
        if check is not None:
            check(merged.numel())
        if merged.numel() > old:
            where = inverse[:old]
            self.feature_sums = self._grow(self.feature_sums, merged.numel(), where)
            self.point_sums = self._grow(self.point_sums, merged.numel(), where)
            self.color_sums = self._grow(self.color_sums, merged.numel(), where)
            counts = torch.zeros(merged.numel(), dtype=torch.long, device=merged.device)
            counts.index_add_(0, where, self.counts)
            self.keys, self.counts = merged, counts
        return inverse[old:]

    def accumulate(
        self, slots: torch.Tensor, points_m: torch.Tensor, features: torch.Tensor, colors_rgb: torch.Tensor
    ) -> None:
        """Add (M, 3) points, (M, E) vectors and (M, 3) colours to the (M,) reserved slots."""
        self._check(points_m, features, colors_rgb)
        self.feature_sums.index_add_(0, slots, features.to(self.feature_sums.dtype))
        self.point_sums.index_add_(0, slots, points_m.double())
        self.color_sums.index_add_(0, slots, colors_rgb.double())
        self.counts.index_add_(0, slots, torch.ones_like(slots))

    def _check(self, points_m: torch.Tensor, features: torch.Tensor, colors_rgb: torch.Tensor) -> None:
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

    @staticmethod
    def _grow(sums: torch.Tensor, size: int, where: torch.Tensor) -> torch.Tensor:
        out = torch.zeros(size, sums.shape[1], dtype=sums.dtype, device=sums.device)
        out.index_add_(0, where, sums)
        return out

    def finish(self, position: VoxelPosition = "centroid", *, consume: bool = False) -> VoxelMap:
        """The averaged map; ``position``: each voxel's point is its ``centroid`` or its ``centre``.
        ``consume``: the map takes the vector sums, divided in place (no copy of the map's largest
        array), and the grid is left empty."""
        if position not in ("centroid", "centre"):
            raise ValueError(f"voxel position must be 'centroid' or 'centre', got {position!r}")
        counts = self.counts.clamp_min(1)
        origin = self.origin_m or (0.0, 0.0, 0.0)
        features = self.feature_sums.div_(counts[:, None]) if consume else self.feature_sums / counts[:, None]
        features.div_(features.norm(dim=-1, keepdim=True).clamp_min(1e-12))  # as F.normalize
        colors = (self.color_sums / counts[:, None]).round().clamp(0, 255).to(torch.uint8)
        if position == "centroid":
            points = self.point_sums / counts[:, None]
        else:
            corner = torch.tensor(origin, dtype=torch.float64, device=self.keys.device)
            points = corner + (unpack_voxel_keys(self.keys).double() + 0.5) * self.voxel_size_m
        keys, total = self.keys.clone(), self.counts.clone()
        if consume:  # empty, and holding none of the map's arrays
            self.keys, self.counts = self.keys.new_zeros(0), self.counts.new_zeros(0)
            self.feature_sums = self.feature_sums.new_zeros(0, self.feature_sums.shape[1])
            self.point_sums, self.color_sums = (
                self.point_sums.new_zeros(0, 3),
                self.color_sums.new_zeros(0, 3),
            )
        return VoxelMap(self.voxel_size_m, origin, keys, points.float(), features, colors, total)

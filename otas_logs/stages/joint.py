"""OTAS Spatial's joint clustering in passes over stored keyframes, in bounded memory.

The result is the in-memory joint clustering's (``spatial.cluster_window`` and ``pool_window``):
PCA needs only the mean and covariance of the rows, accumulated keyframe by keyframe; k-means runs
over the reduced rows (C_r floats per cell) alone; pooling per (frame, cluster) is a sum within one
frame. Only the summation order differs, so labels are the same except where two k-means distances
or two PCA eigenvalues tie within rounding, and pooled vectors agree to float32 rounding.

- :class:`WindowStats`: the valid cells' count, minimum corner and point moments (from the records);
- :class:`TokenMoments`: the rows' mean and covariance, summed per chunk in float32 about a shift
  (the first chunk's mean, so centring loses nothing) and across chunks in float64;
- :func:`keyframe_tokens`: one record's rows as PCA sees them;
- :func:`pooled_vectors`: one record's cells' pooled CLIP vectors from their cluster labels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from otas_logs.config.preset import AlignmentConfig, SpatialConfig
from otas_logs.stages.alignment import clip_to_grid, visual_grid
from otas_logs.stages.keyframe_store import KeyframeRecord
from otas_logs.stages.reduce import principal_axes

__all__ = ["TokenMoments", "WindowStats", "keyframe_tokens", "pooled_vectors", "position_features"]


@dataclass
class WindowStats:
    """Running statistics of a window's valid cells' world points, in float64."""

    cells: int = 0
    low: np.ndarray | None = None  # (3,) minimum corner
    sums: np.ndarray | None = None  # (3,)
    squares: float = 0.0  # sum of |p|^2

    def add(self, record: KeyframeRecord) -> None:
        points = record.points_world_m[record.valid].astype(np.float64)
        if len(points) == 0:
            return
        low = points.min(0)
        self.low = low if self.low is None else np.minimum(self.low, low)
        self.sums = points.sum(0) if self.sums is None else self.sums + points.sum(0)
        self.squares += float((points * points).sum())
        self.cells += len(points)

    def centre_spread(self) -> tuple[torch.Tensor, float]:
        """The points' mean (3,) float32 and RMS distance from it (the ``xyz`` positional term's)."""
        assert self.sums is not None and self.cells > 0  # only asked for a window with cells
        mean = self.sums / self.cells
        spread = math.sqrt(max(self.squares / self.cells - float(mean @ mean), 0.0))
        return torch.from_numpy(mean.astype(np.float32)), max(spread, 1e-6)


def position_features(
    points_m: torch.Tensor, config: SpatialConfig, centre_spread: tuple[torch.Tensor, float] | None = None
) -> torch.Tensor:
    """(M, 3) world points -> (M, 3) positional term, scaled by ``position_weight``. ``xyz`` centres
    on ``centre_spread`` (the window's), by default on the points' own."""
    if config.position_mode == "direction":
        return config.position_weight * F.normalize(points_m, dim=-1)
    if config.position_mode != "xyz":
        raise ValueError(f"spatial.position_mode must be 'direction' or 'xyz', got {config.position_mode!r}")
    if centre_spread is None:
        centre = points_m.mean(0)
        spread = float(((points_m - centre).pow(2).sum(-1).mean().sqrt()).clamp_min(1e-6))
    else:
        centre, spread = centre_spread[0].to(points_m.device), centre_spread[1]
    return config.position_weight * (points_m - centre) / spread


def keyframe_tokens(
    record: KeyframeRecord,
    alignment: AlignmentConfig,
    config: SpatialConfig,
    device: torch.device,
    centre_spread: tuple[torch.Tensor, float] | None = None,
) -> torch.Tensor:
    """(M, C[+3]) float32 rows of the record's valid cells: the DINO tokens resampled bilinearly to
    d x d and L2-normalised (in the preset's order), with the positional term appended and the row
    L2-normalised (weight > 0)."""
    d = alignment.grid_size
    vision = torch.from_numpy(record.vision).to(device).float()[None]
    visual = visual_grid(vision, d, alignment.token_normalization).reshape(d * d, -1)
    valid = torch.from_numpy(record.valid).to(device)
    rows = visual[valid]
    if config.position_weight == 0:
        return rows
    points = torch.from_numpy(record.points_world_m).to(device)[valid]
    return F.normalize(torch.cat([rows, position_features(points, config, centre_spread)], -1), dim=-1)


class TokenMoments:
    """Mean and covariance of rows fed chunk by chunk."""

    def __init__(self) -> None:
        self.count = 0
        self.shift: torch.Tensor | None = None
        self.sums: torch.Tensor | None = None
        self.outer: torch.Tensor | None = None

    def add(self, rows: torch.Tensor) -> None:
        if rows.shape[0] == 0:
            return
        if self.shift is None:
            self.shift = rows.mean(0)
        shifted = rows - self.shift
        sums, outer = shifted.double().sum(0), (shifted.T @ shifted).double()
        self.sums = sums if self.sums is None else self.sums + sums
        self.outer = outer if self.outer is None else self.outer + outer
        self.count += rows.shape[0]

    @property
    def dim(self) -> int:
        return 0 if self.sums is None else int(self.sums.shape[0])

    def mean(self) -> torch.Tensor:
        """(C,) float32."""
        assert self.shift is not None and self.sums is not None  # rows were added
        return (self.shift.double() + self.sums / self.count).float()

    def covariance(self) -> torch.Tensor:
        """(C, C) float64, unbiased (as the in-memory PCA)."""
        assert self.sums is not None and self.outer is not None  # rows were added
        m = self.sums / self.count
        return (self.outer - self.count * torch.outer(m, m)) / max(self.count - 1, 1)

    def axes(self, components: int) -> torch.Tensor:
        """(C, components) float32 principal axes, signed as :func:`reduce.pca_reduce` signs them."""
        return principal_axes(self.covariance()[None], components)[0].float()


def pooled_vectors(
    record: KeyframeRecord, labels: torch.Tensor, alignment: AlignmentConfig, device: torch.device
) -> torch.Tensor:
    """(M,) cluster labels of the record's valid cells -> (M, E): each cell's cluster's mean dense
    CLIP vector over this frame's cells, L2-normalised."""
    d, k = alignment.grid_size, alignment.clusters
    language = torch.from_numpy(record.language).to(device).float()[None]
    cells = clip_to_grid(language, d, alignment.clip_lookup).reshape(d * d, -1)
    values = cells[torch.from_numpy(record.valid).to(device)]
    sums = torch.zeros(k, values.shape[-1], dtype=torch.float32, device=device)
    sums.index_add_(0, labels, values)
    counts = torch.bincount(labels, minlength=k).clamp_min(1)
    return F.normalize(sums / counts[:, None], dim=-1)[labels]

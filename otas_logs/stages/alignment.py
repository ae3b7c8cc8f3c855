"""Token alignment (stages 1-5): visual tokens and dense CLIP features to a d x d label map and k
pooled language vectors per frame."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from otas_logs.config.preset import AlignmentConfig, ClipLookup, TokenNormalization
from otas_logs.errors import ShapeError
from otas_logs.stages.kmeans import cluster
from otas_logs.stages.reduce import pca_reduce

__all__ = [
    "AlignmentBatch",
    "FrameAlignment",
    "align_tokens",
    "clip_to_grid",
    "floor_lookup",
    "pool_by_label",
    "to_grid",
    "visual_grid",
]


@dataclass(frozen=True)
class FrameAlignment:
    """The compact, re-promptable summary of one frame (a few KB)."""

    labels: np.ndarray  # (d, d) uint8 cluster id per cell
    pooled: np.ndarray  # (k, E) float32, L2-normalised; all-zero rows for empty clusters

    @property
    def grid_size(self) -> int:
        return int(self.labels.shape[0])


@dataclass(frozen=True)
class AlignmentBatch:
    labels: torch.Tensor  # (B, d, d) int64
    pooled: torch.Tensor  # (B, k, E) float32
    present: torch.Tensor  # (B, k) bool: the cluster owns at least one cell

    def frames(self) -> list[FrameAlignment]:
        labels = self.labels.to(torch.uint8).cpu().numpy()
        pooled = self.pooled.float().cpu().numpy()
        return [FrameAlignment(labels=lab, pooled=pool) for lab, pool in zip(labels, pooled, strict=True)]


def to_grid(features: torch.Tensor, size: int, mode: str) -> torch.Tensor:
    """(B, h, w, C) -> (B, size, size, C) by ``bilinear`` or pixel-centred ``nearest-exact``."""
    if features.ndim != 4:
        raise ShapeError("features", "(B, h, w, C)", tuple(features.shape))
    x = features.permute(0, 3, 1, 2)
    if mode == "bilinear":
        x = F.interpolate(x, size=(size, size), mode="bilinear", align_corners=False)
    else:
        x = F.interpolate(x, size=(size, size), mode=mode)
    return x.permute(0, 2, 3, 1)


def visual_grid(tokens: torch.Tensor, size: int, normalization: TokenNormalization) -> torch.Tensor:
    """(B, h, w, C) DINO tokens -> (B, size, size, C) L2-normalised, bilinearly resampled cells:
    normalised at the native grid first (``native``, the reference) or after (``resampled``)."""
    if normalization == "native":
        return to_grid(F.normalize(tokens.float(), dim=-1), size, "bilinear")
    return F.normalize(to_grid(tokens.float(), size, "bilinear"), dim=-1)


def floor_lookup(source: int, size: int, device: torch.device | str = "cpu") -> torch.Tensor:
    """(size,) int64 source index of each output cell: ``floor(i * source / size)``, clamped.

    Computed as the reference does, in float32 (``i * (source / size)``, then floor), so that
    the indices are the same where float32 rounding matters.
    """
    scale = source / size
    index = (torch.arange(size, device=device, dtype=torch.float32) * scale).floor()
    return index.clamp(max=source - 1).long()


def clip_to_grid(features: torch.Tensor, size: int, lookup: ClipLookup) -> torch.Tensor:
    """(B, h, w, E) dense CLIP features -> (B, size, size, E) by ``floor`` index lookup (the
    reference) or pixel-centred ``nearest-exact``."""
    if features.ndim != 4:
        raise ShapeError("features", "(B, h, w, E)", tuple(features.shape))
    if lookup == "nearest-exact":
        return to_grid(features, size, "nearest-exact")
    if lookup != "floor":
        raise ValueError(f"CLIP lookup must be 'floor' or 'nearest-exact', got {lookup!r}")
    rows = floor_lookup(features.shape[1], size, features.device)
    cols = floor_lookup(features.shape[2], size, features.device)
    return features[:, rows[:, None], cols[None, :]]


def pool_by_label(values: torch.Tensor, labels: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Masked average pooling: (B, N, E) values, (B, N) labels -> L2-normalised (B, k, E), present (B, k)."""
    one_hot = F.one_hot(labels, k).to(values.dtype)  # (B, N, k)
    counts = one_hot.sum(1)
    means = (one_hot.transpose(1, 2) @ values) / counts.clamp_min(1.0)[..., None]
    return F.normalize(means, dim=-1), counts > 0


def align_tokens(
    dino_tokens: torch.Tensor, clip_dense: torch.Tensor, config: AlignmentConfig
) -> AlignmentBatch:
    """(B, h, w, C) visual tokens and (B, h', w', E) dense CLIP features -> labels and pooled vectors."""
    if dino_tokens.ndim != 4 or clip_dense.ndim != 4 or dino_tokens.shape[0] != clip_dense.shape[0]:
        raise ShapeError(
            "dino_tokens / clip_dense",
            "(B, h, w, C) with the same B",
            (*dino_tokens.shape, *clip_dense.shape),
        )
    d, k = config.grid_size, config.clusters
    batch = dino_tokens.shape[0]
    visual = visual_grid(dino_tokens, d, config.token_normalization).reshape(batch, d * d, -1)
    language = clip_to_grid(clip_dense.float(), d, config.clip_lookup).reshape(batch, d * d, -1)
    reduced = pca_reduce(visual, min(config.pca_components, visual.shape[-1]), solver=config.pca_solver)
    labels = cluster(reduced, config)
    pooled, present = pool_by_label(language, labels, k)
    return AlignmentBatch(labels=labels.reshape(batch, d, d), pooled=pooled, present=present)

"""Batched k-means (Lloyd, k-means++ init) in torch, deterministic for a seed (stage 4).

All batch items run together; iteration stops when every item has converged or after
``iterations``. An empty cluster keeps its previous centre and simply owns no cells.
"""

from __future__ import annotations

import torch

from otas_logs.errors import ShapeError

__all__ = ["kmeans", "kmeans_plus_plus"]


def _squared_distances(x: torch.Tensor, centres: torch.Tensor) -> torch.Tensor:
    """(B, N, D), (B, K, D) -> (B, N, K), clamped at 0 against rounding."""
    d2 = (
        (x * x).sum(-1, keepdim=True)
        - 2.0 * x @ centres.transpose(1, 2)
        + (centres * centres).sum(-1)[:, None]
    )
    return d2.clamp_min_(0.0)


def kmeans_plus_plus(x: torch.Tensor, k: int, seed: int) -> torch.Tensor:
    """k-means++ seeding: each new centre drawn with probability proportional to D^2.

    Every batch item uses the same ``seed``-derived uniforms (inverse-CDF sampling), so a frame's
    clusters do not depend on which batch it was processed in.
    """
    batch, n, _ = x.shape
    rows = torch.arange(batch, device=x.device)
    uniforms = torch.rand(k, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    uniforms = uniforms.to(x.device).expand(batch, k)
    first = (uniforms[:, 0] * n).long().clamp_max(n - 1)
    centres = [x[rows, first]]
    closest = ((x - centres[0][:, None]) ** 2).sum(-1)  # (B, N)
    for j in range(1, k):
        # Fewer distinct points than k: all weights are 0, so draw uniformly instead.
        weights = closest + (closest.sum(-1, keepdim=True) <= 0).to(closest.dtype)
        cdf = weights.double().cumsum(-1)
        target = (uniforms[:, j] * cdf[:, -1])[:, None]
        pick = torch.searchsorted(cdf, target, right=True).squeeze(1).clamp_max(n - 1)
        centres.append(x[rows, pick])
        closest = torch.minimum(closest, ((x - centres[-1][:, None]) ** 2).sum(-1))
    return torch.stack(centres, dim=1)  # (B, K, D)


def kmeans(
    x: torch.Tensor, k: int, *, iterations: int = 50, tolerance: float = 1e-6, seed: int = 0
) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, N, D) -> labels (B, N) int64 and centres (B, K, D)."""
    if x.ndim != 3:
        raise ShapeError("x", "(B, N, D)", tuple(x.shape))
    if not 1 <= k <= x.shape[1]:
        raise ValueError(f"k must be in 1..{x.shape[1]} (the number of points), got {k}")
    x = x.float()
    centres = kmeans_plus_plus(x, k, seed)
    labels = _squared_distances(x, centres).argmin(-1)
    for _ in range(iterations):
        one_hot = torch.nn.functional.one_hot(labels, k).to(x.dtype)  # (B, N, K)
        counts = one_hot.sum(1)  # (B, K)
        sums = one_hot.transpose(1, 2) @ x  # (B, K, D)
        updated = torch.where(counts[..., None] > 0, sums / counts.clamp_min(1.0)[..., None], centres)
        shift = ((updated - centres) ** 2).sum(-1).amax(-1)  # (B,)
        centres = updated
        labels = _squared_distances(x, centres).argmin(-1)
        if bool((shift <= tolerance).all()):
            break
    return labels, centres

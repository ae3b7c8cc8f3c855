"""Batched PCA: centred, no whitening, on the tokens' device (stage 3).

Two solvers of the same projection: ``covariance`` (eigenvectors of the C x C covariance; the only
one OTAS Spatial can stream over its keyframes) and ``svd`` (the reference's ``TorchPCA``: the right
singular vectors of the centred N x C rows). They give the same axes to rounding wherever the
C_r-th and (C_r + 1)-th variances are apart; where those nearly tie the subspace is ill-defined
and each solver's rounding picks its own (docs/parity.md, row 10, has the measurement).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from otas_logs.config.preset import PcaSolver
from otas_logs.errors import ShapeError

__all__ = ["pca_reduce", "principal_axes"]


def pca_reduce(
    tokens: torch.Tensor, components: int, *, normalize: bool = True, solver: PcaSolver = "covariance"
) -> torch.Tensor:
    """(B, N, C) rows -> (B, N, components) projections on the top principal axes of each batch item.

    Each axis's sign is fixed so that its largest-magnitude loading is positive, which makes the
    result deterministic (eigenvectors are only defined up to sign; k-means does not see signs).
    Rows are L2-normalised after.
    """
    if tokens.ndim != 3:
        raise ShapeError("tokens", "(B, N, C)", tuple(tokens.shape))
    if not 1 <= components <= tokens.shape[-1]:
        raise ValueError(f"components must be in 1..{tokens.shape[-1]}, got {components}")
    x = tokens.float()
    centred = x - x.mean(dim=1, keepdim=True)
    if solver == "svd":
        axes = _signed(torch.linalg.svd(centred, full_matrices=False).Vh[:, :components].transpose(1, 2))
    else:
        covariance = centred.transpose(1, 2) @ centred / max(x.shape[1] - 1, 1)  # (B, C, C)
        axes = principal_axes(covariance, components)
    reduced = centred @ axes
    return F.normalize(reduced, dim=-1) if normalize else reduced


def principal_axes(covariance: torch.Tensor, components: int) -> torch.Tensor:
    """(B, C, C) covariances -> (B, C, components) top eigenvectors, largest variance first, each
    signed so that its largest-magnitude loading is positive; in the covariance's dtype."""
    _, vectors = torch.linalg.eigh(covariance)  # ascending eigenvalues
    return _signed(vectors[..., -components:].flip(-1))  # (B, C, r), largest variance first


def _signed(axes: torch.Tensor) -> torch.Tensor:
    """(B, C, r) axes, each multiplied by the sign of its largest-magnitude loading."""
    pivot = axes.abs().argmax(dim=1, keepdim=True)
    signs = torch.gather(axes, 1, pivot).sign()
    return axes * torch.where(signs == 0, torch.ones_like(signs), signs)

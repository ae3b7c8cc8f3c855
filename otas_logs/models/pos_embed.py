"""Resizing learned ViT positional embeddings the way DINOv2 and MaskCLIP do it.

Bicubic with ``scale_factor = (n + 0.1) / n_train`` per axis and no antialiasing. timm's default
resampling antialiases and gives visibly different tokens, so the encoders use this instead.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from otas_logs.errors import ShapeError

__all__ = ["resize_grid_pos_embed"]


def resize_grid_pos_embed(grid_pos: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """(N_train*N_train, C) patch positional embeddings -> (height*width, C)."""
    n_train = round(grid_pos.shape[0] ** 0.5)
    if grid_pos.ndim != 2 or n_train * n_train != grid_pos.shape[0]:
        raise ShapeError("grid_pos", "(N*N, C)", tuple(grid_pos.shape))
    if (height, width) == (n_train, n_train):
        return grid_pos
    channels = grid_pos.shape[1]
    grid = grid_pos.float().reshape(1, n_train, n_train, channels).permute(0, 3, 1, 2)
    scale = ((height + 0.1) / n_train, (width + 0.1) / n_train)
    out = F.interpolate(grid, scale_factor=scale, mode="bicubic", align_corners=False, antialias=False)
    if out.shape[-2:] != (height, width):
        raise ShapeError("resized positional embedding", f"(C, {height}, {width})", tuple(out.shape[1:]))
    return out.permute(0, 2, 3, 1).reshape(height * width, channels).to(grid_pos.dtype)

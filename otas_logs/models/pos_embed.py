"""Resizing learned ViT positional embeddings the way each original model does it.

Two rules exist, and the difference is visible in the tokens (about 0.1 on unit-scale tokens):
- offset rule (MaskCLIP / CLIP, and DINOv2 without registers): bicubic with
  ``scale_factor = (n + 0.1) / n_train`` per axis, no antialiasing;
- size rule (DINOv2 *with registers*, as Meta's hub builds ``dinov2_vits14_reg``:
  ``interpolate_offset=0``, ``interpolate_antialias=True``): bicubic to exactly (n, n), antialiased.
  This is also timm's default resampling, so timm's dynamic-size model agrees with it.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from otas_logs.errors import ShapeError

__all__ = ["CLIP_RULE", "DINOV2_REG_RULE", "PosEmbedRule", "resize_grid_pos_embed"]


@dataclass(frozen=True)
class PosEmbedRule:
    offset: float  # 0: resize to the exact size; else scale_factor = (n + offset) / n_train
    antialias: bool


CLIP_RULE = PosEmbedRule(offset=0.1, antialias=False)
DINOV2_REG_RULE = PosEmbedRule(offset=0.0, antialias=True)


def resize_grid_pos_embed(
    grid_pos: torch.Tensor, height: int, width: int, rule: PosEmbedRule = CLIP_RULE
) -> torch.Tensor:
    """(N_train*N_train, C) patch positional embeddings -> (height*width, C), computed in fp32."""
    n_train = round(grid_pos.shape[0] ** 0.5)
    if grid_pos.ndim != 2 or n_train * n_train != grid_pos.shape[0]:
        raise ShapeError("grid_pos", "(N*N, C)", tuple(grid_pos.shape))
    if (height, width) == (n_train, n_train):
        return grid_pos
    channels = grid_pos.shape[1]
    grid = grid_pos.float().reshape(1, n_train, n_train, channels).permute(0, 3, 1, 2)
    if rule.offset:
        scale = ((height + rule.offset) / n_train, (width + rule.offset) / n_train)
        size = {"scale_factor": scale}
    else:
        size = {"size": (height, width)}
    out = F.interpolate(grid, mode="bicubic", align_corners=False, antialias=rule.antialias, **size)
    if out.shape[-2:] != (height, width):
        raise ShapeError("resized positional embedding", f"(C, {height}, {width})", tuple(out.shape[1:]))
    return out.permute(0, 2, 3, 1).reshape(height * width, channels).to(grid_pos.dtype)

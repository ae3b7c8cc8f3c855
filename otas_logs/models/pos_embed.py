"""Resizing learned ViT positional embeddings to a patch grid.

Two rules exist, and the difference is visible in the tokens (about 0.1 on unit-scale tokens):
- offset rule: bicubic with ``scale_factor = (n + 0.1) / n_train`` per axis, no antialiasing. MaskCLIP
  resizes CLIP's embedding this way, and so does the DINOv2 code the reference vendors, whose class
  defaults (``interpolate_offset=0.1``, ``interpolate_antialias=False``) it keeps for the reg4 model;
- exact rule: bicubic to exactly (n, n), antialiased, as Meta's hub builds ``dinov2_vits14_reg``
  (``interpolate_offset=0``, ``interpolate_antialias=True``); also timm's default resampling.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from otas_logs.config.preset import PosEmbedResize
from otas_logs.errors import ShapeError

__all__ = ["EXACT_RULE", "OFFSET_RULE", "PosEmbedRule", "pos_embed_rule", "resize_grid_pos_embed"]


@dataclass(frozen=True)
class PosEmbedRule:
    offset: float  # 0: resize to the exact size; else scale_factor = (n + offset) / n_train
    antialias: bool


OFFSET_RULE = PosEmbedRule(offset=0.1, antialias=False)
EXACT_RULE = PosEmbedRule(offset=0.0, antialias=True)


def pos_embed_rule(name: PosEmbedResize) -> PosEmbedRule:
    """The rule a preset's ``encoders.dino_pos_embed`` names: ``offset`` or ``exact``."""
    rules = {"offset": OFFSET_RULE, "exact": EXACT_RULE}
    if name not in rules:
        raise ValueError(f"positional-embedding rule must be 'offset' or 'exact', got {name!r}")
    return rules[name]


def resize_grid_pos_embed(
    grid_pos: torch.Tensor,
    height: int,
    width: int,
    rule: PosEmbedRule = OFFSET_RULE,
    *,
    square_input: bool = True,
) -> torch.Tensor:
    """(N_train*N_train, C) patch positional embeddings -> (height*width, C), computed in fp32.

    The embedding is kept as it is only at the training grid of a square input; MaskCLIP also
    resamples it for a non-square input whose patch grid happens to be the training grid (its
    pixels' remainder is dropped), so pass ``square_input=False`` there.
    """
    n_train = round(grid_pos.shape[0] ** 0.5)
    if grid_pos.ndim != 2 or n_train * n_train != grid_pos.shape[0]:
        raise ShapeError("grid_pos", "(N*N, C)", tuple(grid_pos.shape))
    if (height, width) == (n_train, n_train) and square_input:
        return grid_pos
    channels = grid_pos.shape[1]
    grid = grid_pos.float().reshape(1, n_train, n_train, channels).permute(0, 3, 1, 2)
    if rule.offset:
        scale = ((height + rule.offset) / n_train, (width + rule.offset) / n_train)
        out = F.interpolate(
            grid, scale_factor=scale, mode="bicubic", align_corners=False, antialias=rule.antialias
        )
    else:
        out = F.interpolate(
            grid, size=(height, width), mode="bicubic", align_corners=False, antialias=rule.antialias
        )
    if out.shape[-2:] != (height, width):
        raise ShapeError("resized positional embedding", f"(C, {height}, {width})", tuple(out.shape[1:]))
    return out.permute(0, 2, 3, 1).reshape(height * width, channels).to(grid_pos.dtype)

"""Image batches for the encoders: uint8 frames to float tensors, resizing and normalisation."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
import torch.nn.functional as F

from otas_logs.errors import ShapeError

__all__ = [
    "CLIP_MEAN",
    "CLIP_STD",
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "check_image_batch",
    "normalize",
    "resize",
    "short_side_size",
    "to_image_batch",
]

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
CLIP_MEAN = (0.48145466, 0.4578275, 0.40821073)
CLIP_STD = (0.26862954, 0.26130258, 0.27577711)


def to_image_batch(images: Sequence[np.ndarray] | np.ndarray, device: torch.device) -> torch.Tensor:
    """(B, H, W, 3) uint8 RGB frames of one size -> (B, 3, H, W) float32 in [0, 1] on ``device``."""
    stacked = np.stack(list(images)) if not isinstance(images, np.ndarray) else images
    if stacked.ndim != 4 or stacked.shape[-1] != 3 or stacked.dtype != np.uint8:
        raise ShapeError("images", "(B, H, W, 3) uint8", stacked.shape)
    batch = torch.from_numpy(np.ascontiguousarray(stacked)).to(device, non_blocking=True)
    return batch.permute(0, 3, 1, 2).float().div_(255.0)


def check_image_batch(images: torch.Tensor) -> None:
    if images.ndim != 4 or images.shape[1] != 3:
        raise ShapeError("images", "(B, 3, H, W)", tuple(images.shape))


def resize(images: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Antialiased bicubic resize of a (B, 3, H, W) batch, clamped back to [0, 1]."""
    if images.shape[-2:] == (height, width):
        return images
    out = F.interpolate(images, size=(height, width), mode="bicubic", align_corners=False, antialias=True)
    return out.clamp_(0.0, 1.0)


def short_side_size(height: int, width: int, short_px: int, multiple: int) -> tuple[int, int]:
    """Keep the aspect ratio with the short side at ``short_px``; round the long side to ``multiple``."""
    if height <= width:
        long_px = max(multiple, round(width * short_px / height / multiple) * multiple)
        return short_px, long_px
    long_px = max(multiple, round(height * short_px / width / multiple) * multiple)
    return long_px, short_px


def normalize(images: torch.Tensor, mean: Sequence[float], std: Sequence[float]) -> torch.Tensor:
    m = torch.tensor(mean, device=images.device, dtype=images.dtype).view(1, 3, 1, 1)
    s = torch.tensor(std, device=images.device, dtype=images.dtype).view(1, 3, 1, 1)
    return (images - m) / s

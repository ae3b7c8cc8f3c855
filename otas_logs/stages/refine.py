"""From the d x d score maps to image-sized label maps (stage 8): bilinear upsampling, thresholds,
and optional mask refinement with the frame's (once computed) refiner embedding."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from otas_logs.errors import ShapeError
from otas_logs.models.protocols import MaskRefiner
from otas_logs.stages.prompting import BACKGROUND_LABEL

__all__ = ["refine_labels", "upsample_scores"]


def upsample_scores(scores: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """(B, C, d, d) -> (B, C, height, width), bilinear, cell centres on pixel centres."""
    if scores.ndim != 4:
        raise ShapeError("scores", "(B, C, d, d)", tuple(scores.shape))
    if scores.device.type != "cpu":
        return F.interpolate(scores.float(), size=(height, width), mode="bilinear", align_corners=False)
    # OpenCV's INTER_LINEAR is the same half-pixel bilinear rule (to ~1e-6) at 3x torch's speed
    # on one thread; CPU runs are the ones where image-sized maps cost.
    import cv2  # noqa: PLC0415

    source = scores.detach().float().contiguous().numpy()
    out = np.empty((*source.shape[:2], height, width), dtype=np.float32)
    for b, c in np.ndindex(*source.shape[:2]):
        cv2.resize(source[b, c], (width, height), dst=out[b, c], interpolation=cv2.INTER_LINEAR)
    return torch.from_numpy(out)


def refine_labels(
    labels: torch.Tensor, scores_full: torch.Tensor, refiner: MaskRefiner, embedding: object
) -> torch.Tensor:
    """Refine every class mask of every frame; overlaps go to the class with the higher score.

    labels: (B, H, W) uint8; scores_full: (B, C, H, W) normalised, upsampled scores.
    """
    batch, classes = scores_full.shape[:2]
    out = torch.full_like(labels, BACKGROUND_LABEL)
    for frame in range(batch):
        masks = torch.stack([labels[frame] == c + 1 for c in range(classes)])
        refined = refiner.refine(embedding, frame, masks)  # (C, H, W) bool
        ranked = torch.where(refined, scores_full[frame], torch.full_like(scores_full[frame], -torch.inf))
        out[frame] = torch.where(refined.any(0), ranked.argmax(0) + 1, BACKGROUND_LABEL).to(labels.dtype)
    return out

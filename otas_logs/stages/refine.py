"""From the d x d score maps to image-sized label maps (stage 8): upsampling, SAM 2.1 mask prompts and
refinement with the frame's (once computed) refiner embedding.

Without refinement the reference thresholds the d x d cells and upsamples the label map with
PyTorch ``nearest`` (``nearest``); thresholding bilinearly upsampled scores is the alternative
(``bilinear``). With refinement each class is prompted with a mask made from (``refine.mask_prompt``):
- ``continuous``: its normalised d x d map S (the paper's formula, the reference's first release);
- ``binary_cells``: its d x d cells above the threshold (the reference's later HEAD);
- ``binary_mask``: its image-sized mask (this project's first rule; classes without pixels skip SAM).
The map is resized bilinearly to SAM's 256 x 256 prompt grid and becomes logits ``m * 20 - 10``
clipped to +-9.9999 (for ``mask_logit`` 10); ``binary_mask`` thresholds the resized map at 0.5 and
uses +-``mask_logit`` instead.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from otas_logs.config.preset import MaskPrompt
from otas_logs.errors import ShapeError
from otas_logs.models.protocols import MaskRefiner
from otas_logs.stages.prompting import BACKGROUND_LABEL

__all__ = [
    "class_prompts",
    "nearest_index",
    "prompt_logits",
    "refine_labels",
    "upsample_labels",
    "upsample_scores",
]

_LOGIT_CLIP = 0.99999  # the reference clips its +-10 logits to +-9.9999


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


def nearest_index(source: int, size: int, device: torch.device | str = "cpu") -> torch.Tensor:
    """(size,) int64: the source index PyTorch ``nearest`` reads for each output index,
    ``min(floor(i * float32(source / size)), source - 1)``, taken from PyTorch itself."""
    ramp = torch.arange(source, device=device, dtype=torch.float32).view(1, 1, source)
    return F.interpolate(ramp, size=size, mode="nearest").view(size).long()


def upsample_labels(labels: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """(B, d, d) uint8 labels -> (B, height, width) by PyTorch ``nearest`` (the reference's rule)."""
    if labels.ndim != 3:
        raise ShapeError("labels", "(B, d, d)", tuple(labels.shape))
    rows = nearest_index(labels.shape[1], height, labels.device)
    cols = nearest_index(labels.shape[2], width, labels.device)
    if labels.device.type != "cpu":
        return labels.index_select(1, rows).index_select(2, cols)
    # The indices never decrease, so nearest is each cell repeated over its run of pixels: numpy's
    # repeat copies runs, 30x faster than a gather of every pixel on one thread (0.1 vs 3.4 ms for
    # four 640x480 frames), with the same result.
    row_runs = torch.bincount(rows, minlength=labels.shape[1]).numpy()
    col_runs = torch.bincount(cols, minlength=labels.shape[2]).numpy()
    out = np.repeat(np.repeat(labels.numpy(), row_runs, axis=1), col_runs, axis=2)
    return torch.from_numpy(out)


def prompt_logits(
    prompts: torch.Tensor, size: int, mode: MaskPrompt, mask_logit: float = 10.0
) -> torch.Tensor:
    """(M, h, w) mask prompts in [0, 1] -> (M, size, size) SAM mask-prompt logits (see the module)."""
    if prompts.ndim != 3:
        raise ShapeError("prompts", "(M, h, w)", tuple(prompts.shape))
    resized = F.interpolate(prompts[:, None].float(), size=(size, size), mode="bilinear", align_corners=False)
    resized = resized[:, 0]
    if mode == "binary_mask":
        return torch.where(resized > 0.5, mask_logit, -mask_logit)
    if mode not in ("continuous", "binary_cells"):
        raise ValueError(f"mask prompt must be continuous, binary_cells or binary_mask, got {mode!r}")
    limit = mask_logit * _LOGIT_CLIP
    return (resized * (2.0 * mask_logit) - mask_logit).clamp(-limit, limit)


def class_prompts(
    normalised: torch.Tensor, labels: torch.Tensor, cell_labels: torch.Tensor, mode: MaskPrompt
) -> torch.Tensor:
    """One frame's (C, h, w) mask prompts: (C, d, d) normalised scores, (H, W) image labels and
    (d, d) cell labels (both 0 background, i + 1 class i)."""
    classes = torch.arange(1, normalised.shape[0] + 1, device=labels.device)
    if mode == "continuous":
        return normalised
    if mode == "binary_cells":
        return (cell_labels[None] == classes[:, None, None]).float()
    return (labels[None] == classes[:, None, None]).float()


def refine_labels(
    labels: torch.Tensor,
    cell_labels: torch.Tensor,
    normalised: torch.Tensor,
    scores_full: torch.Tensor,
    *,
    refiner: MaskRefiner,
    embedding: object,
    mode: MaskPrompt,
    mask_logit: float = 10.0,
) -> torch.Tensor:
    """Refine every class of every frame; overlaps go to the class with the higher score.

    labels: (B, H, W) uint8 unrefined; cell_labels: (B, d, d) uint8; normalised: (B, C, d, d);
    scores_full: (B, C, H, W) normalised, upsampled scores. In ``binary_mask`` mode a class
    without pixels is not sent to SAM (it would only hallucinate from an all-negative prompt);
    the reference's modes prompt every class.
    """
    batch, classes = scores_full.shape[:2]
    out = torch.full_like(labels, BACKGROUND_LABEL)
    for frame in range(batch):
        prompts = class_prompts(normalised[frame], labels[frame], cell_labels[frame], mode)
        send = prompts.flatten(1).any(1) if mode == "binary_mask" else torch.ones(classes, dtype=torch.bool)
        refined = torch.zeros(classes, *labels.shape[1:], dtype=torch.bool, device=labels.device)
        if bool(send.any()):
            logits = prompt_logits(prompts[send], refiner.prompt_size, mode, mask_logit)
            refined[send] = refiner.refine(embedding, frame, logits).to(labels.device)
        ranked = torch.where(refined, scores_full[frame], torch.full_like(scores_full[frame], -torch.inf))
        out[frame] = torch.where(refined.any(0), ranked.argmax(0) + 1, BACKGROUND_LABEL).to(labels.dtype)
    return out

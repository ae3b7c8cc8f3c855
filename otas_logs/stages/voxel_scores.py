"""Prompts answered on a voxel map: the 2D prompt rule with voxels in place of clusters.

Each voxel's feature is scored like a pooled cluster vector (mean positive minus mean negative
cosine), normalised over the whole map per class (``minmax``) or kept as is (``absolute``), and
thresholded; ``labels`` holds the best passing class per voxel (0: none).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from otas_logs.errors import ShapeError
from otas_logs.models.protocols import TextEncoder
from otas_logs.stages.prompting import PromptSet, assign_classes, cluster_scores, normalise_scores

__all__ = ["VoxelScores", "score_voxels"]


@dataclass(frozen=True)
class VoxelScores:
    class_names: tuple[str, ...]
    raw: torch.Tensor  # (C, V) float32: S per class and voxel
    similarity: torch.Tensor  # (C, V) float32: normalised
    labels: torch.Tensor  # (V,) uint8: 0 none, i + 1 class i


def score_voxels(features: torch.Tensor, prompts: PromptSet, text: TextEncoder) -> VoxelScores:
    """(V, E) L2-normalised voxel features -> scores, normalised maps and labels."""
    if features.ndim != 2:
        raise ShapeError("features", "(V, E)", tuple(features.shape))
    raw = cluster_scores(features[None].float(), prompts, text)  # (1, C, V)
    if features.shape[0] == 0:
        normalised = raw
    else:
        normalised = normalise_scores(raw, prompts.normalization, prompts.min_range)
    labels = assign_classes(normalised, prompts.thresholds)[0]
    return VoxelScores(prompts.class_names, raw[0], normalised[0], labels)

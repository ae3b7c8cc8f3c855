"""Oracle encoders for end-to-end tests: features derived from the ground-truth class map.

The vision and language doubles look each frame up by its exact pixels, then area-average the
one-hot class map onto the grid the real encoder would produce (square for DINO, aspect-kept for
CLIP), so a transposed grid, an off-by-one resampling or a flipped mask shows up as lost IoU.
"""

from __future__ import annotations

import hashlib

import numpy as np
import torch
import torch.nn.functional as F

from otas_logs.models.preprocess import short_side_size, unit_float
from otas_logs.sample.scene import SEMANTIC_CLASSES

CLASS_NAMES = tuple(c.name for c in SEMANTIC_CLASSES)


def image_key(rgb_uint8: np.ndarray) -> str:
    return hashlib.sha1(np.ascontiguousarray(rgb_uint8).tobytes()).hexdigest()


def _orthonormal(rows: int, dim: int, seed: int) -> torch.Tensor:
    q, _ = torch.linalg.qr(torch.randn(dim, rows, generator=torch.Generator().manual_seed(seed)))
    return q.T.contiguous()  # (rows, dim), orthonormal rows


class _GroundTruth:
    def __init__(self, truth: dict[str, np.ndarray]) -> None:
        self.truth = truth

    def fractions(self, images: torch.Tensor, grid: tuple[int, int]) -> torch.Tensor:
        """(B, 3, H, W) uint8 or in [0, 1] -> (B, classes, gh, gw) class fractions per grid cell."""
        levels = (unit_float(images) * 255).round().to(torch.uint8)
        keys = [image_key(im.permute(1, 2, 0).numpy()) for im in levels]
        maps = torch.from_numpy(np.stack([self.truth[k] for k in keys])).long()
        one_hot = F.one_hot(maps, len(CLASS_NAMES)).permute(0, 3, 1, 2).float()
        return F.adaptive_avg_pool2d(one_hot, grid)


class OracleVision:
    model_id = "oracle/vision"
    feature_dim = 64

    def __init__(self, truth: dict[str, np.ndarray], size_px: int = 224, patch_px: int = 14) -> None:
        self.gt = _GroundTruth(truth)
        self.n = size_px // patch_px
        self.vectors = _orthonormal(len(CLASS_NAMES), self.feature_dim, seed=1)

    def grid_size(self, height: int, width: int) -> tuple[int, int]:
        return self.n, self.n

    def encode(self, images: torch.Tensor) -> torch.Tensor:
        fractions = self.gt.fractions(images, (self.n, self.n))
        return torch.einsum("bchw,cd->bhwd", fractions, self.vectors)


class OracleLanguage:
    """Dense CLIP double and its text encoder: class names map to the same vectors."""

    model_id = "oracle/language"
    embed_dim = 32

    def __init__(self, truth: dict[str, np.ndarray], short_side_px: int = 224, patch_px: int = 16) -> None:
        self.gt = _GroundTruth(truth)
        self.short_side_px, self.patch_px = short_side_px, patch_px
        self.vectors = _orthonormal(len(CLASS_NAMES), self.embed_dim, seed=2)

    def grid_size(self, height: int, width: int) -> tuple[int, int]:
        h, w = short_side_size(height, width, self.short_side_px, self.patch_px)
        return h // self.patch_px, w // self.patch_px

    def encode_dense(self, images: torch.Tensor) -> torch.Tensor:
        fractions = self.gt.fractions(images, self.grid_size(*images.shape[-2:]))
        return torch.einsum("bchw,cd->bhwd", fractions, self.vectors)

    def encode_text(self, prompts: list[str]) -> torch.Tensor:
        return (
            torch.stack([self.vectors[CLASS_NAMES.index(p)] for p in prompts])
            if prompts
            else torch.zeros(0, 32)
        )


def ground_truth_by_image(bag) -> dict[str, np.ndarray]:
    """The sample bag's ground-truth class maps keyed by their colour image (see ``image_key``)."""
    return {image_key(bag.rgb[stamp]): bag.semantic[stamp] for stamp in bag.rgb}


def oracle_encoders(bag, runtime, *, grid: int | None = None):
    """An EncoderSet of the oracle doubles for a decoded sample bag; ``grid`` makes their native
    grids as fine as a d x d map (the real encoders' 224 px input gives 16 x 16 and 14 x w)."""
    from otas_logs.models.build import EncoderSet
    from otas_logs.models.weights import WeightsSource

    truth = ground_truth_by_image(bag)
    vision = OracleVision(truth) if grid is None else OracleVision(truth, size_px=grid * 14)
    language = OracleLanguage(truth) if grid is None else OracleLanguage(truth, short_side_px=grid * 16)
    return EncoderSet(vision, language, language, None, runtime, WeightsSource("random"))

"""OTAS 2D on batches of frames: encode, align tokens, prompt, upsample, optionally refine."""

from __future__ import annotations

import contextlib
import dataclasses
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
import torch

from otas_logs.config.preset import Preset, RefineConfig
from otas_logs.models.build import EncoderSet
from otas_logs.models.preprocess import for_encoder, to_uint8_batch
from otas_logs.models.protocols import MaskRefiner, TextEncoder
from otas_logs.stages.alignment import AlignmentBatch, FrameAlignment, align_tokens
from otas_logs.stages.prompting import (
    PromptSet,
    assign_classes,
    cell_scores,
    cluster_scores,
    normalise_scores,
)
from otas_logs.stages.refine import refine_labels, upsample_labels, upsample_scores

__all__ = [
    "STAGES",
    "BatchResult",
    "EncodedBatch",
    "FrameSegmentation",
    "Otas2D",
    "ScoredBatch",
    "StageTimes",
    "score_alignment",
]

STAGES = ("dino", "clip", "reduce_cluster", "pool_prompt", "refine")


@dataclass
class StageTimes:
    """Seconds spent per stage, summed over batches (CUDA synchronised at stage ends when profiling)."""

    seconds: dict[str, float] = field(default_factory=lambda: dict.fromkeys(STAGES, 0.0))
    frames: int = 0


@dataclass(frozen=True)
class EncodedBatch:
    dino_tokens: torch.Tensor  # (B, h, w, C) before normalisation and interpolation
    clip_dense: torch.Tensor  # (B, h', w', E) before resampling


@dataclass(frozen=True)
class FrameSegmentation:
    class_names: tuple[str, ...]
    scores: np.ndarray  # (C, d, d) float32 raw S of each cell's cluster
    similarity: np.ndarray  # (C, d, d) float32 normalised S
    labels: np.ndarray  # (H, W) uint8: 0 background, i + 1 for class i
    refined: bool
    similarity_full: np.ndarray | None = None  # (C, H, W) float32 normalised, when asked for


@dataclass(frozen=True)
class BatchResult:
    alignments: list[FrameAlignment]
    segmentations: list[FrameSegmentation] | None  # None without prompts
    encoded: EncodedBatch | None = None  # kept only when asked for


@dataclass(frozen=True)
class ScoredBatch:
    raw: torch.Tensor  # (B, C, d, d) S per cell
    normalised: torch.Tensor  # (B, C, d, d)
    full: torch.Tensor  # (B, C, H, W) normalised, upsampled bilinearly
    cell_labels: torch.Tensor  # (B, d, d) uint8: the classes of the cells
    labels: torch.Tensor  # (B, H, W) uint8, before refinement

    def select(self, index: torch.Tensor) -> ScoredBatch:
        """The frames ``index`` names, in that order."""
        return ScoredBatch(*(getattr(self, f.name)[index] for f in dataclasses.fields(self)))

    def refined(self, images: torch.Tensor, refiner: MaskRefiner, config: RefineConfig) -> torch.Tensor:
        """(B, H, W) uint8 labels refined by SAM 2.1 on ``images`` (B, 3, H, W), the preset's prompt rule."""
        embedding = refiner.embed(for_encoder(images, refiner))  # once per frame, shared by its classes
        return refine_labels(
            self.labels,
            self.cell_labels,
            self.normalised,
            self.full,
            refiner=refiner,
            embedding=embedding,
            mode=config.mask_prompt,
            mask_logit=config.mask_logit,
        )


def score_alignment(
    labels: torch.Tensor,
    pooled: torch.Tensor,
    prompts: PromptSet,
    text: TextEncoder,
    *,
    image_size: tuple[int, int],
) -> ScoredBatch:
    """Stages 6-8 from the token-alignment result alone: what annotate and re-prompting share.

    ``image_size`` is (height, width) of the frames. The masks follow ``prompts.upsampling``: the
    d x d cells' classes upsampled by ``nearest``, or the bilinear scores thresholded per pixel.
    """
    height, width = image_size
    raw = cell_scores(cluster_scores(pooled, prompts, text), labels)
    normalised = normalise_scores(raw, prompts.normalization, prompts.min_range)
    full = upsample_scores(normalised, height, width)
    cells = assign_classes(normalised, prompts.thresholds)
    if prompts.upsampling == "nearest":
        pixels = upsample_labels(cells, height, width)
    else:
        pixels = assign_classes(full, prompts.thresholds)
    return ScoredBatch(raw, normalised, full, cells, pixels)


class Otas2D:
    """The single-frame OTAS method, run on batches of same-sized frames."""

    def __init__(
        self,
        preset: Preset,
        encoders: EncoderSet,
        prompts: PromptSet | None,
        *,
        profile: bool = False,
        full_similarity: bool = False,
    ) -> None:
        self.preset = preset
        self.encoders = encoders
        self.prompts = prompts
        self.profile = profile
        self.full_similarity = full_similarity  # also return the image-sized normalised maps
        self.times = StageTimes()

    @contextlib.contextmanager
    def _timed(self, stage: str) -> Iterator[None]:
        start = time.perf_counter()
        yield
        if self.profile:
            self.encoders.runtime.synchronize()
        self.times.seconds[stage] += time.perf_counter() - start

    def encode(self, images: torch.Tensor) -> EncodedBatch:
        vision, language = self.encoders.vision, self.encoders.language
        with self._timed("dino"):
            dino = vision.encode(for_encoder(images, vision))
        with self._timed("clip"):
            clip = language.encode_dense(for_encoder(images, language))
        return EncodedBatch(dino_tokens=dino, clip_dense=clip)

    def align(self, encoded: EncodedBatch) -> AlignmentBatch:
        with self._timed("reduce_cluster"):
            return align_tokens(encoded.dino_tokens, encoded.clip_dense, self.preset.alignment)

    def segment(self, alignment: AlignmentBatch, images: torch.Tensor) -> list[FrameSegmentation]:
        if self.prompts is None:
            raise ValueError("segment needs prompts")
        p = self.prompts
        height, width = images.shape[-2:]
        with self._timed("pool_prompt"):
            scored = score_alignment(
                alignment.labels, alignment.pooled, p, self.encoders.text, image_size=(height, width)
            )
        labels = scored.labels
        refiner = self.encoders.refiner
        if refiner is not None:
            with self._timed("refine"):
                labels = scored.refined(images, refiner, self.preset.refine)
        raw_np, norm_np, labels_np = (
            t.float().cpu().numpy() for t in (scored.raw, scored.normalised, labels)
        )
        full_np = scored.full.cpu().numpy() if self.full_similarity else [None] * len(raw_np)
        return [
            FrameSegmentation(p.class_names, r, n, lab.astype(np.uint8), refiner is not None, full)
            for r, n, lab, full in zip(raw_np, norm_np, labels_np, full_np, strict=True)
        ]

    def run(self, images: np.ndarray | list[np.ndarray], *, keep_features: bool = False) -> BatchResult:
        """(B, H, W, 3) uint8 RGB frames -> per-frame alignments and, with prompts, segmentations."""
        batch = to_uint8_batch(images, self.encoders.runtime.device)  # each model converts what it reads
        encoded = self.encode(batch)
        alignment = self.align(encoded)
        segmentations = self.segment(alignment, batch) if self.prompts is not None else None
        self.times.frames += batch.shape[0]
        return BatchResult(
            alignments=alignment.frames(),
            segmentations=segmentations,
            encoded=encoded if keep_features else None,
        )

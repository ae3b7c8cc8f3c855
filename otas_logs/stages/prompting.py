"""Prompting (stages 6-7): similarity of pooled vectors to prompts, normalisation, thresholds, classes.

S = mean cosine over a class's positives minus mean cosine over the (shared) negatives. ``minmax``
normalises S per image and class, (S - min) / max(max - min, min_range) (the paper default; it puts
something above the threshold even when the class is absent); ``absolute`` thresholds S itself.
Multi-class: argmax of the normalised scores over the classes that pass their threshold; cells where
none passes get label 0 (background / unknown), class i gets label i + 1.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from otas_logs.config.preset import PromptConfig
from otas_logs.errors import ShapeError
from otas_logs.models.protocols import TextEncoder

__all__ = [
    "BACKGROUND_LABEL",
    "PromptSet",
    "assign_classes",
    "cell_scores",
    "cluster_scores",
    "normalise_scores",
]

BACKGROUND_LABEL = 0


@dataclass(frozen=True)
class PromptSet:
    class_names: tuple[str, ...]
    positives: tuple[tuple[str, ...], ...]  # per class, template applied
    negatives: tuple[str, ...]
    thresholds: tuple[float, ...]
    normalization: str = "minmax"
    min_range: float = 0.05

    @classmethod
    def from_config(
        cls, config: PromptConfig, *, positive: Sequence[str] = (), negative: Sequence[str] = ()
    ) -> PromptSet | None:
        """The preset's prompts; ``positive`` / ``negative`` (from the CLI) replace the preset's.

        Returns None when there is nothing to prompt for.
        """
        fill = config.template.format
        negatives = tuple(fill(t) for t in (negative or config.negative))
        if positive or (config.positive and not config.classes):
            texts = tuple(fill(t) for t in (positive or config.positive))
            return cls(
                ("positive",),
                (texts,),
                negatives,
                (config.mode_threshold,),
                config.normalization,
                config.min_range,
            )
        if not config.classes:
            return None
        return cls(
            class_names=tuple(c.name for c in config.classes),
            positives=tuple(tuple(fill(t) for t in c.positive) for c in config.classes),
            negatives=negatives,
            thresholds=tuple(
                config.mode_threshold if c.threshold is None else c.threshold for c in config.classes
            ),
            normalization=config.normalization,
            min_range=config.min_range,
        )

    def texts(self) -> list[str]:
        """Every distinct prompt text, positives first, in a stable order."""
        return list(dict.fromkeys([t for group in self.positives for t in group] + list(self.negatives)))

    def to_dict(self) -> dict[str, object]:
        return {
            "classes": [
                {"name": n, "positive": list(p), "threshold": t}
                for n, p, t in zip(self.class_names, self.positives, self.thresholds, strict=True)
            ],
            "negative": list(self.negatives),
            "normalization": self.normalization,
            "min_range": self.min_range,
        }


def cluster_scores(pooled: torch.Tensor, prompts: PromptSet, text: TextEncoder) -> torch.Tensor:
    """(B, k, E) L2-normalised pooled vectors -> (B, C, k) raw scores S per class and cluster."""
    if pooled.ndim != 3:
        raise ShapeError("pooled", "(B, k, E)", tuple(pooled.shape))
    texts = prompts.texts()
    index = {t: i for i, t in enumerate(texts)}
    cosine = pooled.float() @ text.encode_text(texts).to(pooled.device).T  # (B, k, P)
    negative = (
        cosine[..., [index[t] for t in prompts.negatives]].mean(-1)
        if prompts.negatives
        else torch.zeros(cosine.shape[:2], device=cosine.device)
    )
    per_class = [cosine[..., [index[t] for t in group]].mean(-1) - negative for group in prompts.positives]
    return torch.stack(per_class, dim=1)


def cell_scores(scores: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """(B, C, k) per-cluster scores, (B, d, d) labels -> (B, C, d, d): every cell its cluster's score."""
    batch, classes, _ = scores.shape
    flat = labels.reshape(batch, 1, -1).expand(batch, classes, -1)
    return torch.gather(scores, 2, flat).reshape(batch, classes, *labels.shape[1:])


def normalise_scores(scores: torch.Tensor, mode: str, min_range: float = 0.05) -> torch.Tensor:
    """Per-image, per-class normalisation of (B, C, ...) score maps."""
    if mode == "absolute":
        return scores
    if mode != "minmax":
        raise ValueError(f"normalization must be 'minmax' or 'absolute', got {mode!r}")
    flat = scores.flatten(2)
    low = flat.amin(-1)[..., None]
    high = flat.amax(-1)[..., None]
    return ((flat - low) / (high - low).clamp_min(min_range)).reshape(scores.shape)


def assign_classes(normalised: torch.Tensor, thresholds: Sequence[float]) -> torch.Tensor:
    """(B, C, ...) normalised scores -> (B, ...) uint8 labels, 0 where no class passes."""
    limit = torch.tensor(thresholds, device=normalised.device, dtype=normalised.dtype)
    limit = limit.view(1, -1, *([1] * (normalised.ndim - 2)))
    passing = normalised > limit
    best = torch.where(passing, normalised, torch.full_like(normalised, -torch.inf)).argmax(1)
    return torch.where(passing.any(1), best + 1, BACKGROUND_LABEL).to(torch.uint8)

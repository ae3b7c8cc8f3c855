"""Prompting (stages 6-7): similarity of pooled vectors to prompts, normalisation, thresholds, classes.

S = mean cosine over a class's positives minus mean cosine over its negatives (shared plus own). ``minmax``
normalises S per image and class, (S - min) / (max(max - min, min_range) + 1e-8) (the paper default,
with the reference's epsilon; it puts something above the threshold even when the class is absent);
``absolute`` thresholds S itself.
Multi-class: argmax of the normalised scores over the classes that pass their threshold; cells where
none passes get label 0 (background / unknown), class i gets label i + 1.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from otas_logs.config.classes import ClassesFile
from otas_logs.config.preset import MAX_PROMPTS, MaskUpsampling, Normalization, PromptConfig
from otas_logs.errors import PipelineConfigError, ShapeError
from otas_logs.models.protocols import TextEncoder

__all__ = [
    "BACKGROUND_LABEL",
    "PALETTE",
    "PromptClass",
    "PromptSet",
    "assign_classes",
    "cell_scores",
    "cluster_scores",
    "normalise_scores",
    "topic_safe",
]

BACKGROUND_LABEL = 0


# A fixed palette (RGB) for classes without a colour: distinct, readable over outdoor scenes.
PALETTE = (
    (230, 25, 75),
    (60, 180, 75),
    (255, 225, 25),
    (0, 130, 200),
    (245, 130, 48),
    (145, 30, 180),
    (70, 240, 240),
    (240, 50, 230),
    (210, 245, 60),
    (250, 190, 212),
    (0, 128, 128),
    (170, 110, 40),
)


def topic_safe(name: str) -> str:
    """A class name as a ROS topic token: lower case, [a-z0-9_], not starting with a digit."""
    token = re.sub(r"[^a-z0-9]+", "_", name.strip().lower()).strip("_") or "class"
    return f"c_{token}" if token[0].isdigit() else token


@dataclass(frozen=True)
class PromptClass:
    name: str  # topic-safe (see topic_safe)
    positives: tuple[str, ...]  # template applied
    negatives: tuple[str, ...]  # shared plus the class's own, template applied
    threshold: float
    color: tuple[int, int, int]


@dataclass(frozen=True)
class PromptSet:
    """The classes to score and how their scores become masks or labels.

    Made with :meth:`single` (one positive set) or :meth:`from_config` (preset, CLI prompts or a
    classes file). Every class's threshold must be finite, and the distinct prompt texts at most
    ``MAX_PROMPTS``; else construction raises ``PipelineConfigError``.

    Attributes:
        classes: The classes, in label order (class i gets label i + 1).
        normalization: Per-image min-max of the scores ("minmax"), or the raw score ("absolute").
        min_range: Floor of the min-max denominator.
        multi_class: True: named classes and a label map; False: one positive set.
        upsampling: Masks from the d x d cells (nearest), or from bilinearly upsampled scores.
    """

    classes: tuple[PromptClass, ...]
    normalization: Normalization = "minmax"
    min_range: float = 0.05
    multi_class: bool = False  # True: named classes and a label map; False: one positive set
    upsampling: MaskUpsampling = "nearest"  # masks from the d x d cells (nearest) or bilinear scores

    def __post_init__(self) -> None:
        # every way in: --prompt, --classes, presets, stored prompts, query's --threshold
        for c in self.classes:
            if not math.isfinite(c.threshold):  # NaN compares false everywhere: no cell would pass
                raise PipelineConfigError(
                    f"class {c.name!r}: threshold {c.threshold} must be a finite number"
                )
        count = len(self.texts())
        if count > MAX_PROMPTS:
            raise PipelineConfigError(
                f"{count} distinct prompts (positives and negatives of {len(self.classes)} classes, "
                f"template applied): at most {MAX_PROMPTS} per run"
            )

    @classmethod
    def single(
        cls,
        positives: Sequence[str],
        negatives: Sequence[str] = (),
        threshold: float = 0.5,
        *,
        normalization: Normalization = "minmax",
        min_range: float = 0.05,
        upsampling: MaskUpsampling = "nearest",
    ) -> PromptSet:
        name = topic_safe(positives[0])
        only = PromptClass(name, tuple(positives), tuple(negatives), threshold, PALETTE[0])
        return cls((only,), normalization=normalization, min_range=min_range, upsampling=upsampling)

    @classmethod
    def from_config(
        cls,
        config: PromptConfig,
        *,
        positive: Sequence[str] = (),
        negative: Sequence[str] = (),
        classes_file: ClassesFile | None = None,
    ) -> PromptSet | None:
        """Precedence: CLI prompts, then a --classes file, then the preset's classes or positives.

        ``negative`` (from the CLI) replaces the shared negatives; a lone empty string
        (``--negative ""``) means no negatives, as the reference's default ``neg_prompts=[""]``.
        Returns None when there is nothing to prompt for.
        """
        fill = config.template.format
        normalization, min_range, upsampling = config.normalization, config.min_range, config.mask_upsampling
        if positive or (config.positive and not config.classes and classes_file is None):
            shared = tuple(fill(t) for t in _negatives(negative, config.negative))
            raw = positive or config.positive
            texts = [fill(t) for t in raw]
            single = cls.single(
                texts,
                shared,
                config.mode_threshold,
                normalization=normalization,
                min_range=min_range,
                upsampling=upsampling,
            )
            named = dataclasses.replace(single.classes[0], name=topic_safe(raw[0]))  # not the template
            return dataclasses.replace(single, classes=(named,))
        if classes_file is not None:
            specs = classes_file.classes
            shared_raw = _negatives(negative, classes_file.negatives, config.negative)
        elif config.classes:
            specs, shared_raw = config.classes, _negatives(negative, config.negative)
        else:
            return None
        shared = tuple(dict.fromkeys(fill(t) for t in shared_raw))
        built = []
        for i, c in enumerate(specs):
            own = tuple(t for t in dict.fromkeys(fill(n) for n in _negatives(c.negatives)) if t not in shared)
            color = PALETTE[i % len(PALETTE)]
            if c.color is not None:  # three integers 0..255 (checked when the classes were read)
                red, green, blue = c.color
                color = (red, green, blue)
            threshold = config.mode_threshold if c.threshold is None else c.threshold
            positives = tuple(fill(t) for t in c.prompts)
            built.append(PromptClass(topic_safe(c.name), positives, shared + own, threshold, color))
        names = [b.name for b in built]
        if len(set(names)) != len(names):
            raise PipelineConfigError(f"class names collide once made topic-safe: {names}")
        return cls(
            tuple(built),
            normalization=normalization,
            min_range=min_range,
            multi_class=True,
            upsampling=upsampling,
        )

    @property
    def class_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.classes)

    @property
    def thresholds(self) -> tuple[float, ...]:
        return tuple(c.threshold for c in self.classes)

    def texts(self) -> list[str]:
        """Every distinct prompt text, positives first, in a stable order."""
        everything = [t for c in self.classes for t in c.positives] + [
            t for c in self.classes for t in c.negatives
        ]
        return list(dict.fromkeys(everything))

    def to_dict(self) -> dict[str, object]:
        return {
            "classes": [
                {
                    "name": c.name,
                    "positive": list(c.positives),
                    "negative": list(c.negatives),
                    "threshold": c.threshold,
                    "color": list(c.color),
                }
                for c in self.classes
            ],
            "multi_class": self.multi_class,
            "normalization": self.normalization,
            "min_range": self.min_range,
            "upsampling": self.upsampling,
        }


def _negatives(*sources: Sequence[str]) -> tuple[str, ...]:
    """Negatives from the first non-empty source; a lone ``""`` there means none (the reference's
    ``neg_prompts=[""]``), not a prompt of the empty string."""
    for texts in sources:
        if texts:
            return () if tuple(texts) == ("",) else tuple(texts)
    return ()


def cluster_scores(pooled: torch.Tensor, prompts: PromptSet, text: TextEncoder) -> torch.Tensor:
    """(B, k, E) L2-normalised pooled vectors -> (B, C, k) raw scores S per class and cluster."""
    if pooled.ndim != 3:
        raise ShapeError("pooled", "(B, k, E)", tuple(pooled.shape))
    texts = prompts.texts()
    index = {t: i for i, t in enumerate(texts)}
    embeddings = text.encode_text(texts).to(pooled.device).float().T  # (E, P)
    # one product per frame: a batched product's last bits depend on the batch size, and a frame
    # must score the same in annotate (any batch) and in prompt (any batch)
    cosine = torch.stack([frame.float() @ embeddings for frame in pooled])  # (B, k, P)

    def mean_of(group: tuple[str, ...]) -> torch.Tensor:
        if not group:
            return torch.zeros(cosine.shape[:2], device=cosine.device)
        return cosine[..., [index[t] for t in group]].mean(-1)

    return torch.stack([mean_of(c.positives) - mean_of(c.negatives) for c in prompts.classes], dim=1)


def cell_scores(scores: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """(B, C, k) per-cluster scores, (B, d, d) labels -> (B, C, d, d): every cell its cluster's score."""
    batch, classes, _ = scores.shape
    flat = labels.reshape(batch, 1, -1).expand(batch, classes, -1)
    return torch.gather(scores, 2, flat).reshape(batch, classes, *labels.shape[1:])


def normalise_scores(scores: torch.Tensor, mode: Normalization, min_range: float = 0.05) -> torch.Tensor:
    """Per-image, per-class normalisation of (B, C, ...) score maps."""
    if mode == "absolute":
        return scores
    if mode != "minmax":
        raise ValueError(f"normalization must be 'minmax' or 'absolute', got {mode!r}")
    flat = scores.flatten(2)
    low = flat.amin(-1)[..., None]
    high = flat.amax(-1)[..., None]
    return ((flat - low) / ((high - low).clamp_min(min_range) + 1e-8)).reshape(scores.shape)


def assign_classes(normalised: torch.Tensor, thresholds: Sequence[float]) -> torch.Tensor:
    """(B, C, ...) normalised scores -> (B, ...) uint8 labels, 0 where no class passes."""
    if normalised.shape[1] == 1:  # one class: the same result without the argmax temporaries
        if normalised.device.type == "cpu":  # numpy's comparison is ~5x torch's on one CPU thread
            above = normalised[:, 0].contiguous().numpy() > float(thresholds[0])
            return torch.from_numpy(above.view(np.uint8))
        return (normalised[:, 0] > float(thresholds[0])).to(torch.uint8)
    limit = torch.tensor(thresholds, device=normalised.device, dtype=normalised.dtype)
    limit = limit.view(1, -1, *([1] * (normalised.ndim - 2)))
    passing = normalised > limit
    best = torch.where(passing, normalised, torch.full_like(normalised, -torch.inf)).argmax(1)
    return torch.where(passing.any(1), best + 1, BACKGROUND_LABEL).to(torch.uint8)

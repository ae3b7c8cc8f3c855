"""The small interfaces the stages call, so another backbone (DINOv3, RADIO) or a test double fits.

Every method takes a (B, 3, H, W) float RGB batch in [0, 1] on the encoder's device, does its own
resizing and normalisation, and returns float32 tensors on that device. An implementation with a
true ``accepts_uint8`` attribute is given the frames' uint8 levels instead (the built-in encoders
and SAM: their 8-bit resize reads the bytes, with no float batch made and converted back);
``preprocess.for_encoder`` chooses.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import torch

__all__ = ["DenseLanguageEncoder", "MaskRefiner", "TextEncoder", "VisionEncoder"]


@runtime_checkable
class VisionEncoder(Protocol):
    """Self-supervised patch tokens (E_v)."""

    model_id: str
    feature_dim: int

    def grid_size(self, height: int, width: int) -> tuple[int, int]: ...

    def encode(self, images: torch.Tensor) -> torch.Tensor:
        """-> (B, h, w, feature_dim) tokens, before any normalisation or interpolation."""
        ...


@runtime_checkable
class DenseLanguageEncoder(Protocol):
    """Per-patch vision-language features (E_vl) in the text encoder's embedding space."""

    model_id: str
    embed_dim: int

    def grid_size(self, height: int, width: int) -> tuple[int, int]: ...

    def encode_dense(self, images: torch.Tensor) -> torch.Tensor:
        """-> (B, h, w, embed_dim) dense features, not normalised."""
        ...


@runtime_checkable
class TextEncoder(Protocol):
    """E_text: prompt strings to L2-normalised embeddings (implementations cache by text)."""

    model_id: str  # stored with the annotations; re-prompting and queries check it
    embed_dim: int

    def encode_text(self, prompts: Sequence[str]) -> torch.Tensor:
        """-> (P, embed_dim) L2-normalised."""
        ...


@runtime_checkable
class MaskRefiner(Protocol):
    """R: encode a batch once, then refine any number of mask prompts per frame against it."""

    model_id: str
    prompt_size: int  # s: prompts are (M, s, s) logits

    def embed(self, images: torch.Tensor) -> object: ...

    def refine(self, embedding: object, frame: int, logits: torch.Tensor) -> torch.Tensor:
        """(M, s, s) float mask-prompt logits of frame ``frame`` -> (M, H, W) bool refined masks."""
        ...

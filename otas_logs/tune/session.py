"""The state behind ``otas-logs tune``: a sample of an annotated log's frames held in memory, scored
against the classes the page sends, and saved as a ``--classes`` file.

Pure Python (no Flask): the page's server calls :meth:`TuneSession.masks` on every edit, so the
sample's tokens are stacked once per frame size and the text encoder's vectors are cached per
prompt string; a keystroke costs one text pass for the new string at most, then the same scoring
as ``annotate`` and ``prompt`` (:func:`otas_logs.stages.pipeline.score_alignment`).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from otas_logs.config.classes import ClassesFile
from otas_logs.config.preset import Preset
from otas_logs.errors import NotAnnotatedError, UsageError
from otas_logs.formats.annotated_cameras import choose_camera
from otas_logs.formats.annotated_log import (
    AnnotatedLog,
    CopyFeed,
    TokenFrame,
    require_tokens,
    same_shape_groups,
)
from otas_logs.models.preprocess import to_image_batch
from otas_logs.models.protocols import MaskRefiner, TextEncoder
from otas_logs.stages.pipeline import score_alignment
from otas_logs.stages.prompting import PromptSet
from otas_logs.stages.refine import refine_labels
from otas_logs.tune.images import display_size
from otas_logs.tune.state import TuneState

__all__ = [
    "DEFAULT_FRAMES",
    "MaskResult",
    "TuneSession",
    "load_sample",
    "spread_indices",
]

DEFAULT_FRAMES = 32
_TEXT_CACHE = 4096  # prompt strings kept; a session types far fewer


@dataclass(frozen=True)
class MaskResult:
    labels: tuple[np.ndarray, ...]  # per sample frame (H, W) uint8: 0 background, i + 1 class i
    colors: tuple[tuple[int, int, int], ...]  # per class, as scored
    coverage: dict[str, float]  # class name -> fraction of the sample's pixels
    compute_ms: float
    refined: int | None = None  # the sample index refined by SAM 2.1, if any


def spread_indices(total: int, count: int) -> list[int]:
    """``count`` indices spread evenly over ``range(total)``, first and last included."""
    if total <= count:
        return list(range(total))
    return sorted({round(i * (total - 1) / (count - 1)) for i in range(count)} if count > 1 else {0})


def load_sample(
    source: Path | AnnotatedLog, text: TextEncoder, frames: int = DEFAULT_FRAMES, camera: str | None = None
) -> list[TokenFrame]:
    """Up to ``frames`` token frames (with their colour images) spread over an annotated MCAP: over
    every camera's frames in log order, or the frames of ``camera`` (its name, or its topic segment).
    ``source``: the log's path, or the log already opened (and checked) by the caller."""
    if frames < 1:
        raise UsageError(f"`frames` {frames}: at least 1")
    if isinstance(source, AnnotatedLog):  # opened (and checked) by the caller
        log = source
    else:
        require_tokens(source)  # a log never annotated says so, rather than that it has no provenance
        log = AnnotatedLog.open(source)
    path = log.path
    reader = log.reader(lambda _topic: False)  # nothing is copied: the feed stays empty
    cameras = choose_camera(log.cameras, camera, path)
    tokens = ", ".join(c.tokens for c in cameras)
    counts = [log.message_count(c.tokens) for c in cameras]
    total = None if None in counts else sum(n for n in counts if n is not None)
    wanted = set(spread_indices(total, frames)) if total is not None else None
    kept: list[TokenFrame] = []
    expected = (text.model_id, text.embed_dim)
    for i, frame in enumerate(_token_frames(reader, CopyFeed(), cameras, expected)):
        if wanted is None or i in wanted:
            kept.append(frame)
    if not kept:
        raise NotAnnotatedError(f"{path}: no {tokens} messages (annotate the log first)")
    if wanted is None:  # no statistics record: every frame was read, keep a spread of them
        kept = [kept[i] for i in spread_indices(len(kept), frames)]
    return kept


def _token_frames(source: Any, feed: Any, cameras: Sequence[Any], expected: tuple[str, int]) -> Any:
    for batch in source.token_batches(feed, cameras, 1, expected):
        yield from batch


class _CachedText:
    """A text encoder that encodes each prompt string once: typing repeats most of them."""

    def __init__(self, text: TextEncoder) -> None:
        self._text = text
        self.model_id, self.embed_dim = text.model_id, text.embed_dim
        self._vectors: dict[str, torch.Tensor] = {}

    def encode_text(self, prompts: Sequence[str]) -> torch.Tensor:

        new = [p for p in dict.fromkeys(prompts) if p not in self._vectors]
        if new and len(self._vectors) + len(new) > _TEXT_CACHE:
            self._vectors.clear()  # every string of this call is encoded again, not only the new ones
            new = list(dict.fromkeys(prompts))
        if new:
            for p, v in zip(new, self._text.encode_text(new), strict=True):
                self._vectors[p] = v.detach().float().cpu()
        if not prompts:
            return torch.zeros(0, self.embed_dim)
        return torch.stack([self._vectors[p] for p in prompts])


@dataclass(frozen=True)
class _Group:
    """Sample frames of one image size and grid, stacked once for batched scoring."""

    members: tuple[int, ...]
    size: tuple[int, int]  # (height, width)
    labels: torch.Tensor  # (B, d, d) int64
    pooled: torch.Tensor  # (B, k, E) float32


class TuneSession:
    """A sample of token frames and how they score against the page's classes.

    ``refiner`` builds the SAM 2.1 refiner on first use (None: the preset names none, and
    ``refine_unavailable`` says why). Calls are serialised: the server answers from several threads.
    """

    def __init__(
        self,
        frames: Sequence[TokenFrame],
        preset: Preset,
        text: TextEncoder,
        *,
        refiner: Callable[[], MaskRefiner] | None = None,
        refine_unavailable: str = "the preset names no refiner",
        source: Path | None = None,
    ) -> None:
        if not frames:
            raise NotAnnotatedError(f"{source or 'the log'}: no token frames to tune on")
        self.frames = tuple(frames)
        self.preset = preset
        self.source = source
        self._text = _CachedText(text)
        self._make_refiner = refiner
        self._refiner: MaskRefiner | None = None
        self.refine_unavailable = None if refiner is not None else refine_unavailable
        self._embeddings: dict[int, object] = {}
        self._lock = threading.Lock()
        self._groups = _groups(self.frames)

    @property
    def can_refine(self) -> bool:
        return self._make_refiner is not None

    def prompt_set(self, state: TuneState) -> PromptSet | None:
        """The state as ``prompt --classes`` would read it: the preset's template and normalisation."""

        if not state.classes:
            return None
        named = ClassesFile(path=Path("tune"), negatives=state.negatives, classes=state.classes)
        return PromptSet.from_config(self.preset.prompts, classes_file=named)

    def masks(self, state: TuneState, *, refine: int | None = None) -> MaskResult:
        """Every sample frame's label map for ``state`` at :func:`display_size` (coverage counts those
        pixels); with ``refine``, that frame is scored at full size, refined by SAM 2.1, resampled."""
        with self._lock:
            start = time.perf_counter()
            prompts = self.prompt_set(state)
            if prompts is None:
                empty = tuple(np.zeros(display_size(*f.image_size[::-1]), np.uint8) for f in self.frames)
                return MaskResult(empty, (), {}, (time.perf_counter() - start) * 1e3)
            labels = self._score(prompts, refine)
            coverage = _coverage(labels, prompts.class_names)
            colors = tuple(c.color for c in prompts.classes)
            named = {p.name: s.name for p, s in zip(prompts.classes, state.classes, strict=True)}
            coverage = {named[k]: v for k, v in coverage.items()}  # the names the page shows
            elapsed = (time.perf_counter() - start) * 1e3
            return MaskResult(tuple(labels), colors, coverage, elapsed, refine)

    def _score(self, prompts: PromptSet, refine: int | None) -> list[np.ndarray]:

        out: list[np.ndarray | None] = [None] * len(self.frames)
        for group in self._groups:
            shown = display_size(*group.size)
            scored = score_alignment(group.labels, group.pooled, prompts, self._text, image_size=shown)
            maps = scored.labels.cpu().numpy()
            for j, i in enumerate(group.members):
                out[i] = maps[j]
                if i == refine:
                    out[i] = _resized(self._refined(prompts, group, j, i), shown)
        return [o if o is not None else np.zeros((1, 1), np.uint8) for o in out]

    def _refined(self, prompts: PromptSet, group: _Group, j: int, index: int) -> np.ndarray:

        frame = self.frames[index]
        if self._make_refiner is None:
            raise UsageError(f"refinement is off: {self.refine_unavailable}")
        if frame.rgb is None:
            raise UsageError(f"frame {index}: its colour image is not in the log, it cannot be refined")
        if self._refiner is None:
            self._refiner = self._make_refiner()
        # SAM refines at the image's size, as annotate and prompt do
        one = score_alignment(
            group.labels[j : j + 1], group.pooled[j : j + 1], prompts, self._text, image_size=group.size
        )
        if index not in self._embeddings:  # SAM's image pass is the slow part: once per frame
            self._embeddings = {index: self._refiner.embed(to_image_batch([frame.rgb], one.full.device))}
        config = self.preset.refine
        labels = refine_labels(
            one.labels,
            one.cell_labels,
            one.normalised,
            one.full,
            refiner=self._refiner,
            embedding=self._embeddings[index],
            mode=config.mask_prompt,
            mask_logit=config.mask_logit,
        )
        return labels[0].cpu().numpy()


def _resized(labels: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    import cv2  # noqa: PLC0415

    if labels.shape == size:
        return labels
    return cv2.resize(labels, (size[1], size[0]), interpolation=cv2.INTER_NEAREST)


def _groups(frames: Sequence[TokenFrame]) -> tuple[_Group, ...]:
    groups = []
    for size, index in same_shape_groups(frames):
        labels = np.stack([frames[i].alignment.labels for i in index]).astype(np.int64)
        pooled = np.stack([frames[i].alignment.pooled for i in index]).astype(np.float32)
        groups.append(
            _Group(tuple(index), (size[1], size[0]), torch.from_numpy(labels), torch.from_numpy(pooled))
        )
    return tuple(groups)


def _coverage(labels: Sequence[np.ndarray], names: Sequence[str]) -> dict[str, float]:
    counts = np.zeros(len(names) + 1, np.int64)
    for lab in labels:
        counts += np.bincount(lab.ravel(), minlength=len(names) + 1)[: len(names) + 1]
    total = max(int(counts.sum()), 1)
    return {name: float(counts[i + 1]) / total for i, name in enumerate(names)}

"""``otas-logs eval``: OTAS 2D over a dataset with ground truth, scored per class; several presets
side by side with their model frames/s."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from otas_logs.config.preset import Preset
from otas_logs.eval.datasets import Protocol
from otas_logs.eval.metrics import SegmentationScores
from otas_logs.eval.report import EvalRun
from otas_logs.models.build import EncoderSet
from otas_logs.stages.pipeline import Otas2D

__all__ = ["evaluate"]


def evaluate(
    protocol: Protocol,
    preset: Preset,
    encoders: EncoderSet,
    *,
    config: str,
    dataset: str,
    max_frames: int | None = None,
    on_frame: Callable[[], None] | None = None,
) -> EvalRun:
    """Score every sample of ``protocol`` (up to ``max_frames``) with ``preset``."""
    pipeline = Otas2D(preset, encoders, protocol.prompts)
    scores = SegmentationScores(protocol.class_names)
    batch: list = []
    model_seconds = 0.0

    def flush() -> float:
        start = time.perf_counter()
        result = pipeline.run([s.rgb for s in batch])
        seconds = time.perf_counter() - start
        for sample, seg in zip(batch, result.segmentations or [], strict=True):
            scores.add(protocol.predicted_classes(np.asarray(seg.labels)), sample.truth)
            if on_frame is not None:
                on_frame()
        batch.clear()
        return seconds

    for sample in protocol.samples:
        if max_frames is not None and scores.frames + len(batch) >= max_frames:
            break
        if batch and (len(batch) == preset.runtime.batch_size or batch[0].rgb.shape != sample.rgb.shape):
            model_seconds += flush()
        batch.append(sample)
    if batch:
        model_seconds += flush()
    return EvalRun(
        config,
        dataset,
        protocol.name,
        scores.frames,
        model_seconds,
        tuple(scores.result(protocol.reported)),
        encoders.weights.is_random,
    )

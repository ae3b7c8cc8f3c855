"""Segmentation metrics for evaluation: per class, pooled over all frames and averaged over frames.

Pooled: one confusion count over every evaluated pixel of every frame (ORFD's official protocol).
Per frame: IoU, F-score, precision and recall of each frame where the class is present in the
ground truth, then their mean (the convention a third-party replication suspected for RELLIS-3D).
Pixels marked ignore in the ground truth count nowhere.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from otas_logs.config.label_ids import IGNORE_ID
from otas_logs.errors import ShapeError

__all__ = ["ClassCounts", "ClassMetrics", "SegmentationScores", "ratios"]


@dataclass
class ClassCounts:
    tp: int = 0
    fp: int = 0
    fn: int = 0

    def add(self, tp: int, fp: int, fn: int) -> None:
        self.tp, self.fp, self.fn = self.tp + tp, self.fp + fp, self.fn + fn


def ratios(tp: float, fp: float, fn: float) -> dict[str, float]:
    """IoU, F-score, precision and recall; a ratio with a zero denominator is NaN."""

    def div(a: float, b: float) -> float:
        return a / b if b else float("nan")

    return {
        "iou": div(tp, tp + fp + fn),
        "f_score": div(2 * tp, 2 * tp + fp + fn),
        "precision": div(tp, tp + fp),
        "recall": div(tp, tp + fn),
    }


@dataclass(frozen=True)
class ClassMetrics:
    name: str
    pooled: dict[str, float]
    per_frame_mean: dict[str, float]
    tp: int
    fp: int
    fn: int
    frames_present: int

    def to_json_dict(self) -> dict:
        return self.__dict__.copy()


@dataclass
class SegmentationScores:
    """Accumulates (predicted, ground-truth) label maps whose values are class indices 0..C-1."""

    class_names: tuple[str, ...]
    ignore_index: int = IGNORE_ID
    counts: dict[str, ClassCounts] = field(default_factory=dict)
    frame_ratios: dict[str, list[dict[str, float]]] = field(default_factory=dict)
    frames: int = 0

    def add(self, predicted: np.ndarray, truth: np.ndarray) -> None:
        if predicted.shape != truth.shape:
            raise ShapeError(
                "predicted / truth", f"the same (H, W), ground truth {truth.shape}", predicted.shape
            )
        keep = truth != self.ignore_index
        for c, name in enumerate(self.class_names):
            p, t = (predicted == c) & keep, (truth == c) & keep
            tp, fp, fn = int((p & t).sum()), int((p & ~t).sum()), int((~p & t).sum())
            self.counts.setdefault(name, ClassCounts()).add(tp, fp, fn)
            if t.any():  # present: nothing predicted is precision 0, not undefined
                frame = {k: 0.0 if np.isnan(v) else v for k, v in ratios(tp, fp, fn).items()}
                self.frame_ratios.setdefault(name, []).append(frame)
        self.frames += 1

    def result(self, names: tuple[str, ...] | None = None) -> list[ClassMetrics]:
        """Metrics of ``names`` (default: every class)."""
        out = []
        for name in names or self.class_names:
            counts = self.counts.get(name, ClassCounts())
            frames = self.frame_ratios.get(name, [])
            mean = {
                k: float(np.mean([f[k] for f in frames])) if frames else float("nan") for k in ratios(0, 0, 0)
            }
            out.append(
                ClassMetrics(
                    name,
                    ratios(counts.tp, counts.fp, counts.fn),
                    mean,
                    counts.tp,
                    counts.fp,
                    counts.fn,
                    len(frames),
                )
            )
        return out

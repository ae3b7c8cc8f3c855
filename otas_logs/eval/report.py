"""Evaluation results as a markdown table like the paper's and as JSON."""

from __future__ import annotations

import math
from dataclasses import dataclass

from otas_logs.eval.metrics import ClassMetrics

__all__ = ["EvalRun", "markdown_report"]


@dataclass(frozen=True)
class EvalRun:
    """One preset over one dataset."""

    config: str  # the preset's name (and overrides)
    dataset: str
    protocol: str
    frames: int
    model_seconds: float
    metrics: tuple[ClassMetrics, ...]
    random_weights: bool

    @property
    def frames_per_s(self) -> float:
        return self.frames / self.model_seconds if self.model_seconds else 0.0

    def to_json_dict(self) -> dict:
        return {
            "config": self.config,
            "dataset": self.dataset,
            "protocol": self.protocol,
            "frames": self.frames,
            "model_seconds": self.model_seconds,
            "frames_per_s": self.frames_per_s,
            "random_weights": self.random_weights,
            "classes": [m.to_json_dict() for m in self.metrics],
        }


def _pct(value: float) -> str:
    return "-" if math.isnan(value) else f"{100 * value:.2f}"


def markdown_report(runs: list[EvalRun]) -> str:
    """Per class: pooled IoU / F / precision / recall, the per-frame mean IoU, fps; then the counts."""
    lines = [f"# otas-logs eval: {runs[0].dataset} ({runs[0].protocol})", ""]
    if any(r.random_weights for r in runs):
        lines += ["**RANDOM WEIGHTS: these numbers check the harness; they are not results.**", ""]
    lines += [
        "| config | class | IoU | F-score | precision | recall | mean IoU (frames) | frames/s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in runs:
        for m in r.metrics:
            p = m.pooled
            cells = [_pct(p[k]) for k in ("iou", "f_score", "precision", "recall")]
            cells.append(_pct(m.per_frame_mean["iou"]))
            lines.append(f"| {r.config} | {m.name} | {' | '.join(cells)} | {r.frames_per_s:.2f} |")
    lines += [
        "",
        "IoU, F-score, precision, recall: pooled over all frames (one confusion count). Mean IoU: over",
        "the frames where the class is in the ground truth.",
    ]
    if any(r.protocol == "log-3d" for r in runs):
        lines.append("3D rows count voxels of the whole map against ground-truth voxels (majority vote).")
    lines += ["", "| config | class | TP | FP | FN | frames with the class |", "|---|---|---|---|---|---|"]
    for r in runs:
        lines += [
            f"| {r.config} | {m.name} | {m.tp} | {m.fp} | {m.fn} | {m.frames_present} |" for m in r.metrics
        ]
    return "\n".join(lines) + "\n"

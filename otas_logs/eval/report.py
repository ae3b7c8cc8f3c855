"""Evaluation results as a markdown table like the paper's and as JSON."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from otas_logs.eval.metrics import ClassMetrics

if TYPE_CHECKING:
    from otas_logs.eval.sweep import SweepResult

__all__ = ["CameraMetrics", "EvalRun", "markdown_report"]


@dataclass(frozen=True)
class CameraMetrics:
    """One camera's share of a run over a log with several cameras."""

    camera: str
    frames: int
    metrics: tuple[ClassMetrics, ...]

    def to_json_dict(self) -> dict:
        return {
            "camera": self.camera,
            "frames": self.frames,
            "classes": [m.to_json_dict() for m in self.metrics],
        }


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
    sweep: SweepResult | None = None  # the threshold sweep, when asked for
    cameras: tuple[CameraMetrics, ...] = ()  # several cameras: each one's scores (metrics: all)
    notes: tuple[str, ...] = ()  # what else the run counted (LiDAR: the points no camera saw)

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
            **({} if self.sweep is None else {"best_thresholds": self.best_thresholds()}),
            **({"cameras": [c.to_json_dict() for c in self.cameras]} if self.cameras else {}),
            **({"notes": list(self.notes)} if self.notes else {}),
        }

    def best_thresholds(self) -> dict[str, float | None]:
        """Per class, the sweep's threshold with the best IoU (None: IoU never defined)."""
        if self.sweep is None:
            return {}
        best = {name: self.sweep.best(name) for name in self.sweep.counts}
        return {name: None if i is None else self.sweep.thresholds[i] for name, i in best.items()}


def _pct(value: float) -> str:
    return "-" if math.isnan(value) else f"{100 * value:.2f}"


def _camera_lines(runs: Sequence[EvalRun]) -> list[str]:
    lines = [
        "",
        "## By camera",
        "",
        "| config | camera | frames | class | IoU | F-score | precision | recall | mean IoU (frames) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in runs:
        for c in r.cameras:
            for m in c.metrics:
                p = m.pooled
                cells = [_pct(p[k]) for k in ("iou", "f_score", "precision", "recall")]
                cells.append(_pct(m.per_frame_mean["iou"]))
                lines.append(f"| {r.config} | {c.camera} | {c.frames} | {m.name} | {' | '.join(cells)} |")
    lines += ["", "The first table pools every camera's frames; here each camera is scored on its own."]
    return lines


def _sweep_lines(runs: Sequence[EvalRun], files: Sequence[str]) -> list[str]:
    lines = [
        "",
        "## Threshold sweep",
        "",
        "| config | class | preset threshold | IoU there | best-IoU threshold | best IoU |",
        "|---|---|---|---|---|---|",
    ]
    for r in runs:
        if r.sweep is None:
            continue
        for name in r.sweep.counts:
            metrics, best, own = r.sweep.metrics(name), r.sweep.best(name), r.sweep.preset_index(name)
            cells = [
                "-" if own is None else f"{r.sweep.thresholds[own]:g}",
                "-" if own is None else _pct(metrics[own]["iou"]),
                "-" if best is None else f"{r.sweep.thresholds[best]:g}",
                "-" if best is None else _pct(metrics[best]["iou"]),
            ]
            lines.append(f"| {r.config} | {name} | {' | '.join(cells)} |")
    lines += ["", "One threshold for every class, on the normalised similarity maps of the same run."]
    if any(r.sweep is not None and r.sweep.refined for r in runs):
        lines.append("The sweep's masks are not refined (SAM 2.1 runs once, at the preset threshold).")
    if files:
        lines.append(f"Every threshold: {', '.join(files)}.")
    return lines


def markdown_report(runs: list[EvalRun], *, sweep_files: Sequence[str] = ()) -> str:
    """The runs' scores as markdown, in the paper's layout.

    Per class: pooled IoU / F / precision / recall, the per-frame mean IoU, fps; then the counts,
    and the threshold sweep's best thresholds when the runs have one. Random weights are flagged
    in bold; several cameras add a table of each camera's scores.

    Args:
        runs: The runs, at least one (the title names the first one's dataset and protocol).
        sweep_files: The files holding every threshold of the sweep, named under its table.

    Returns:
        The report, ending with a newline.
    """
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
    if any(r.protocol == "log-points" for r in runs):
        lines.append("LiDAR rows count the scans' points a camera sees; frames/s counts scans.")
    lines += [f"{r.config}: {note}" for r in runs for note in r.notes]
    if any(r.cameras for r in runs):
        lines += _camera_lines(runs)
    lines += ["", "| config | class | TP | FP | FN | frames with the class |", "|---|---|---|---|---|---|"]
    for r in runs:
        lines += [
            f"| {r.config} | {m.name} | {m.tp} | {m.fp} | {m.fn} | {m.frames_present} |" for m in r.metrics
        ]
    if any(r.sweep is not None for r in runs):
        lines += _sweep_lines(runs, sweep_files)
    return "\n".join(lines) + "\n"

"""``eval``'s threshold sweep: IoU, precision and recall per class against the mask threshold.

The normalised similarity maps of every frame are computed once (the models run once); each
threshold of the sweep re-assigns the classes from them exactly as the pipeline does
(``assign_classes``, then the preset's mask upsampling), one threshold for every class. Refinement
(SAM 2.1) is not re-run per threshold: with a refiner the sweep scores the unrefined masks.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from otas_logs.eval.metrics import SegmentationScores, ratios
from otas_logs.stages.prompting import assign_classes
from otas_logs.stages.refine import upsample_labels
from otas_logs.writers.atomic import atomic_output

if TYPE_CHECKING:  # both import torch; the report and the CSV do not need it
    from otas_logs.stages.pipeline import FrameSegmentation
    from otas_logs.stages.prompting import PromptSet

__all__ = [
    "CSV_COLUMNS",
    "SWEEP_THRESHOLDS",
    "SweepResult",
    "ThresholdSweep",
    "sweep_csv",
    "sweep_paths",
    "write_sweep",
]

SWEEP_THRESHOLDS = tuple(round(i / 20, 2) for i in range(21))  # 0, 0.05, ..., 1
CSV_COLUMNS = (
    "config",
    "class",
    "threshold",
    "iou",
    "precision",
    "recall",
    "f_score",
    "tp",
    "fp",
    "fn",
    "preset_threshold",
    "best_iou",
)


@dataclass(frozen=True)
class SweepResult:
    """Per reported class, the (tp, fp, fn) counts at each threshold, pooled over all frames."""

    thresholds: tuple[float, ...]
    counts: dict[str, tuple[tuple[int, int, int], ...]]
    preset_thresholds: dict[str, float]
    refined: bool = False  # the report's masks were refined; the sweep's are not

    def metrics(self, name: str) -> list[dict[str, float]]:
        return [ratios(*c) for c in self.counts[name]]

    def best(self, name: str) -> int | None:
        """Index of the threshold with the best IoU (the lowest on a tie); None if IoU is never defined."""
        ious = np.array([m["iou"] for m in self.metrics(name)], dtype=np.float64)
        return None if np.isnan(ious).all() else int(np.nanargmax(ious))

    def preset_index(self, name: str) -> int | None:
        threshold = self.preset_thresholds.get(name)
        return None if threshold is None else self.thresholds.index(threshold)


@dataclass
class ThresholdSweep:
    """Accumulates the sweep frame by frame, beside the report's own scores."""

    prompts: PromptSet
    class_names: tuple[str, ...]  # the protocol's classes
    reported: tuple[str, ...]
    to_classes: Callable[[np.ndarray], np.ndarray]  # OTAS labels -> protocol class indices
    grid: Sequence[float] = SWEEP_THRESHOLDS
    refined: bool = False
    scores: list[SegmentationScores] = field(default_factory=list)
    thresholds: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        # the preset's own thresholds are rows too, so the report's operating point is in the sweep
        own = {round(float(t), 6) for t in self.prompts.thresholds}
        self.thresholds = tuple(sorted({round(float(t), 6) for t in self.grid} | own))
        self.scores = [SegmentationScores(self.class_names) for _ in self.thresholds]

    def add(self, seg: FrameSegmentation, truth: np.ndarray) -> None:
        import torch  # noqa: PLC0415

        self.refined = self.refined or seg.refined
        height, width = truth.shape
        bilinear = self.prompts.upsampling != "nearest"
        if bilinear and seg.similarity_full is None:
            raise ValueError("bilinear mask upsampling: the sweep needs the image-sized similarity")
        maps = torch.from_numpy(np.ascontiguousarray(seg.similarity_full if bilinear else seg.similarity))
        classes = len(self.prompts.classes)
        for t, scores in zip(self.thresholds, self.scores, strict=True):
            labels = assign_classes(maps[None], (t,) * classes)
            if not bilinear:
                labels = upsample_labels(labels, height, width)
            scores.add(self.to_classes(labels[0].numpy()), truth)

    def result(self) -> SweepResult:
        counts = {}
        for name in self.reported:
            rows = [s.result((name,))[0] for s in self.scores]
            counts[name] = tuple((m.tp, m.fp, m.fn) for m in rows)
        return SweepResult(self.thresholds, counts, self._preset_thresholds(), self.refined)

    def _preset_thresholds(self) -> dict[str, float]:
        by_name = dict(zip(self.prompts.class_names, self.prompts.thresholds, strict=True))
        only = self.prompts.thresholds[0] if len(self.prompts.thresholds) == 1 else None
        out = {}
        for name in self.reported:
            threshold = by_name.get(name, only)  # ORFD: the one prompt class is reported by another name
            if threshold is not None:
                out[name] = round(float(threshold), 6)
        return out


def sweep_paths(base: Path) -> tuple[Path, Path]:
    """The CSV and PNG beside a report (``r.md`` -> ``r.sweep.csv``, ``r.sweep.png``)."""
    stem = base.with_suffix("").name
    return base.with_name(f"{stem}.sweep.csv"), base.with_name(f"{stem}.sweep.png")


def _cell(value: float) -> str:
    return "" if math.isnan(value) else f"{value:.6f}"


def sweep_csv(runs: Sequence[tuple[str, SweepResult]]) -> str:
    """One row per (config, class, threshold); ``best_iou`` and ``preset_threshold`` mark rows."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for config, sweep in runs:
        for name in sweep.counts:
            best, own = sweep.best(name), sweep.preset_index(name)
            for i, (t, m) in enumerate(zip(sweep.thresholds, sweep.metrics(name), strict=True)):
                tp, fp, fn = sweep.counts[name][i]
                ratios_ = [_cell(m[k]) for k in ("iou", "precision", "recall", "f_score")]
                writer.writerow([config, name, f"{t:g}", *ratios_, tp, fp, fn, int(i == own), int(i == best)])
    return out.getvalue()


def _plot(runs: Sequence[tuple[str, SweepResult]], path: Path) -> None:
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")  # files only, never a window
    from matplotlib import pyplot as plt  # noqa: PLC0415

    panels = [(config, sweep, name) for config, sweep in runs for name in sweep.counts]
    cols = min(3, len(panels))
    rows = math.ceil(len(panels) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.5 * cols, 3.4 * rows), squeeze=False)
    for ax in axes.flat[len(panels) :]:
        ax.set_visible(False)
    for ax, (config, sweep, name) in zip(axes.flat, panels, strict=False):
        metrics = sweep.metrics(name)
        for key, label in (("iou", "IoU"), ("precision", "precision"), ("recall", "recall")):
            ax.plot(sweep.thresholds, [m[key] for m in metrics], label=label, marker=".")
        own = sweep.preset_index(name)
        if own is not None:
            ax.axvline(sweep.thresholds[own], color="grey", linestyle="--", label="preset threshold")
        best = sweep.best(name)
        if best is not None:
            t, iou = sweep.thresholds[best], metrics[best]["iou"]
            ax.axvline(t, color="red", linewidth=1)
            ax.plot([t], [iou], "r*", markersize=12, label=f"best IoU {iou:.3f} at {t:g}")
        ax.set(title=f"{config}: {name}", xlabel="threshold", xlim=(0, 1), ylim=(0, 1.02))
        ax.legend(fontsize="small")
    fig.tight_layout()
    try:
        fig.savefig(path, format="png", dpi=100)  # the temporary's name has no .png suffix
    finally:
        plt.close(fig)


def write_sweep(
    runs: Sequence[tuple[str, SweepResult]], csv_path: Path, png_path: Path, *, overwrite: bool
) -> None:
    """The CSV and the plot, each written atomically."""
    with atomic_output(csv_path, overwrite=overwrite) as temporary:
        temporary.write_text(sweep_csv(runs), encoding="utf-8")
    with atomic_output(png_path, overwrite=overwrite) as temporary:
        _plot(runs, temporary)

"""The per-log work of ``otas-logs label``: one pure function, run in-process, in a worker process or
as a Ray task.

``label_log`` reads one log's colour frames (no depth or poses needed), runs OTAS 2D with the job's
classes and writes, under the task's own staging folder only:
- ``images/<stem>/<stamp_ns>.jpg`` and ``masks/<stem>/<stamp_ns>.png`` (uint8: 0 background,
  1..N the classes in the classes file's order, 255 ignore);
- ``coco/<stem>.json`` (RLE masks per class and image) when ``coco`` is asked for;
- ``annotated/<stem>.mcap`` (the ``annotate`` output) when ``mcap`` is asked for;
- ``manifest.jsonl``: one line per labelled frame.
The caller moves a finished staging folder into the dataset, so a crash leaves no half log behind.
"""

from __future__ import annotations

import contextlib
import json
import shutil
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from otas_logs.config.preset import Preset
from otas_logs.frames.options import ReaderOptions
from otas_logs.models.weights import WeightsSource
from otas_logs.stages.prompting import PromptSet

__all__ = ["IGNORE_ID", "LogResult", "LogTask", "label_log"]

IGNORE_ID = 255
_ENCODERS: dict[tuple, object] = {}  # per process: built once, reused for every log of the job


@dataclass(frozen=True)
class LogTask:
    log: Path
    stem: str
    staging: Path  # this log's folder; emptied first
    preset: Preset
    prompts: PromptSet
    weights: WeightsSource
    device: str = "cpu"
    formats: frozenset[str] = frozenset({"png"})
    every_s: float | None = None
    stride: int = 1
    show_progress: bool = False  # a frame progress bar (in-process runs: workers would interleave)


@dataclass(frozen=True)
class LogResult:
    stem: str
    status: str  # "done" or "failed"
    frames: int = 0
    seconds: float = 0.0
    error: str | None = None
    warnings: tuple[str, ...] = field(default_factory=tuple)


def label_log(task: LogTask, encoders: object | None = None) -> LogResult:
    """Label one log; any failure is returned as a ``failed`` result with its one-line error."""
    start = time.perf_counter()
    try:
        if task.staging.exists():
            shutil.rmtree(task.staging)
        frames, warnings = _label(task, encoders or _encoders_for(task))
    except Exception as err:  # a failing log must not stop the others: record it
        message = f"{type(err).__name__}: {err}".splitlines()[0] if str(err) else type(err).__name__
        if not _is_expected(err):
            message += f" ({traceback.extract_tb(err.__traceback__)[-1].name})"
        return LogResult(task.stem, "failed", seconds=time.perf_counter() - start, error=message)
    return LogResult(task.stem, "done", frames, time.perf_counter() - start, None, warnings)


def _is_expected(err: Exception) -> bool:
    from otas_logs.errors import OtasError  # noqa: PLC0415

    return isinstance(err, OtasError)


def _encoders_for(task: LogTask) -> object:
    from otas_logs.models.build import build_encoders  # noqa: PLC0415
    from otas_logs.models.runtime import Runtime, resolve_device  # noqa: PLC0415

    key = (json.dumps(task.preset.to_dict(), sort_keys=True), task.weights, task.device)
    if key not in _ENCODERS:
        runtime = Runtime(resolve_device(task.device), task.preset.runtime.precision)
        _ENCODERS.clear()
        _ENCODERS[key] = build_encoders(task.preset, task.weights, runtime, warn=False)
    return _ENCODERS[key]


def _label(task: LogTask, encoders: object) -> tuple[int, tuple[str, ...]]:
    import cv2  # noqa: PLC0415

    from otas_logs.frames.reader import FrameReader  # noqa: PLC0415
    from otas_logs.progress import frame_progress  # noqa: PLC0415
    from otas_logs.stages.pipeline import Otas2D  # noqa: PLC0415

    reader = FrameReader(task.log, ReaderOptions(depth_topic="", with_pose=False, stride=task.stride))
    images, masks = task.staging / "images" / task.stem, task.staging / "masks" / task.stem
    images.mkdir(parents=True)
    masks.mkdir(parents=True)
    pipeline = Otas2D(task.preset, encoders, task.prompts)  # type: ignore[arg-type]
    coco = _Coco(task.prompts) if "coco" in task.formats else None
    rows, last_ns = [], None
    batch: list = []

    def flush() -> None:
        result = pipeline.run([f.rgb for f in batch])
        for frame, seg in zip(batch, result.segmentations or [], strict=True):
            labels = np.asarray(seg.labels, dtype=np.uint8)
            image_path, mask_path = images / f"{frame.stamp_ns}.jpg", masks / f"{frame.stamp_ns}.png"
            bgr = cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR)
            if not (
                cv2.imwrite(str(image_path), bgr, [cv2.IMWRITE_JPEG_QUALITY, 95])
                and cv2.imwrite(str(mask_path), labels)
            ):
                raise OSError(f"{image_path.parent}: cannot write the frame's image or mask (disk full?)")
            counts = np.bincount(labels.reshape(-1), minlength=256)
            pixels = {c.name: int(counts[i + 1]) for i, c in enumerate(task.prompts.classes)}
            rows.append(
                {
                    "log": task.stem,
                    "stamp_ns": frame.stamp_ns,
                    "image": f"images/{task.stem}/{image_path.name}",
                    "mask": f"masks/{task.stem}/{mask_path.name}",
                    "width": int(labels.shape[1]),
                    "height": int(labels.shape[0]),
                    "pixels": pixels,
                }
            )
            if coco is not None:
                coco.add(rows[-1], labels)
        batch.clear()

    progress = frame_progress(None, f"label {task.stem}") if task.show_progress else contextlib.nullcontext()
    with progress as advance:
        for frame in reader:
            # a stamp going backwards (a clock reset, joined logs) restarts the spacing
            if (
                task.every_s is not None
                and last_ns is not None
                and 0 <= frame.stamp_ns - last_ns < task.every_s * 1e9
            ):
                continue
            last_ns = frame.stamp_ns
            if batch and (
                len(batch) == task.preset.runtime.batch_size or batch[0].rgb.shape != frame.rgb.shape
            ):
                flush()
            batch.append(frame)
            if advance is not None:
                advance()
        if batch:
            flush()
    if coco is not None:
        (task.staging / "coco").mkdir()
        (task.staging / "coco" / f"{task.stem}.json").write_text(json.dumps(coco.to_json()))
    if "mcap" in task.formats:
        _annotated_mcap(task, encoders)
    with open(task.staging / "manifest.jsonl", "w", encoding="utf-8") as out:
        out.writelines(json.dumps(r, sort_keys=True) + "\n" for r in rows)
    return len(rows), tuple(reader.report.warnings)


def _annotated_mcap(task: LogTask, encoders: object) -> None:
    from otas_logs.jobs.annotate import AnnotateRequest, annotate  # noqa: PLC0415

    out = task.staging / "annotated" / f"{task.stem}.mcap"
    options = ReaderOptions(depth_topic="", with_pose=False, stride=task.stride)
    annotate(AnnotateRequest(task.log, out), task.preset, encoders, task.prompts, options)  # type: ignore[arg-type]


class _Coco:
    """COCO instances with one RLE annotation per class present in an image (pycocotools)."""

    def __init__(self, prompts: PromptSet) -> None:
        self.categories = [{"id": i + 1, "name": c.name} for i, c in enumerate(prompts.classes)]
        self.images: list[dict] = []
        self.annotations: list[dict] = []

    def add(self, row: dict, labels: np.ndarray) -> None:
        from pycocotools import mask as coco_mask  # noqa: PLC0415

        image_id = len(self.images) + 1
        self.images.append(
            {
                "id": image_id,
                "file_name": row["image"],
                "width": row["width"],
                "height": row["height"],
                "stamp_ns": row["stamp_ns"],
            }
        )
        for category in self.categories:
            binary = labels == category["id"]
            if not binary.any():
                continue
            rle = coco_mask.encode(np.asfortranarray(binary.astype(np.uint8)))
            self.annotations.append(
                {
                    "id": len(self.annotations) + 1,
                    "image_id": image_id,
                    "category_id": category["id"],
                    "segmentation": {"size": rle["size"], "counts": rle["counts"].decode("ascii")},
                    "area": float(coco_mask.area(rle)),
                    "bbox": [float(v) for v in coco_mask.toBbox(rle)],
                    "iscrowd": 0,
                }
            )

    def to_json(self) -> dict:
        return {"images": self.images, "annotations": self.annotations, "categories": self.categories}

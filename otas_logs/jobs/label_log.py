"""The per-log work of ``otas-logs label``: one pure function, run in-process, in a worker process or
as a Ray task.

``label_log`` reads the colour frames of every camera of one log (no depth or poses needed), runs
OTAS 2D with the job's classes and writes, under the task's own staging folder only:
- ``images/<stem>/<stamp_ns>.jpg`` and ``masks/<stem>/<stamp_ns>.png`` (uint8: 0 background,
  1..N the classes in the classes file's order, 255 ignore); a stamp seen again in the log gets
  ``<stamp_ns>-1``, ``-2``, ... so that every frame has its own files. A log with several cameras
  puts each camera's files in a folder of its own, ``images/<stem>/<camera>/...``
  (``<camera>``: ``annotations.camera_keys``, e.g. ``robot_cam_front``);
- ``coco/<stem>.json`` (RLE masks per class and image) when ``coco`` is asked for;
- ``annotated/<stem>.mcap`` (the ``annotate`` output) when ``mcap`` is asked for;
- ``contact_sheets/<stem>.png``: up to 16 frames spread over the log with their masks and a legend;
- ``manifest.jsonl``: one line per labelled frame, naming its camera (``camera``: as ``info``
  prints it).
The caller moves a finished staging folder into the dataset, so a crash leaves no half log behind.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import tempfile
import time
import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np

from otas_logs import __version__
from otas_logs.config.preset import Preset
from otas_logs.errors import OtasError, UsageError
from otas_logs.formats.annotated import camera_keys
from otas_logs.frames.lidar_topics import resolve_lidar_topics
from otas_logs.frames.options import ReaderOptions
from otas_logs.frames.reader import FrameReader, camera_batches
from otas_logs.jobs.annotate import AnnotateRequest, annotate, open_annotate_input
from otas_logs.jobs.label_dataset import is_safe_stem, log_paths
from otas_logs.jobs.label_objects import upload_staged_log
from otas_logs.jobs.scan_labels import ScanLabelling, pose_source
from otas_logs.models.build import build_encoders
from otas_logs.models.runtime import Runtime, resolve_device
from otas_logs.models.weights import WeightsSource
from otas_logs.progress import Progress, no_progress
from otas_logs.sinks.contact_sheet import contact_sheet, sample_indices
from otas_logs.sinks.cvat_xml import CvatXml
from otas_logs.sinks.label_studio import LabelStudioTasks
from otas_logs.sinks.semantic_kitti import SemanticKittiWriter, lidar_folder_key
from otas_logs.sinks.yolo_seg import yolo_lines
from otas_logs.sources.inspect import inspect_log
from otas_logs.stages.pipeline import Otas2D
from otas_logs.stages.point_labels import PointLabelOptions
from otas_logs.stages.prompting import PromptSet
from otas_logs.storage.urls import Location

if TYPE_CHECKING:
    from otas_logs.frames.reader import FrameReader
    from otas_logs.frames.records import Frame
    from otas_logs.jobs.annotate import AnnotateInput
    from otas_logs.jobs.scan_labels import ScanLabelling
    from otas_logs.models.build import EncoderSet
    from otas_logs.sinks.semantic_kitti import SemanticKittiWriter
    from otas_logs.stages.point_labels import LabelledScan, PointLabelOptions

__all__ = ["LogResult", "LogStatus", "LogTask", "label_log"]

LogStatus = Literal["done", "failed"]

_ENCODERS: dict[tuple, EncoderSet] = {}  # per process: built once, reused for every log of the job


@dataclass(frozen=True)
class LogTask:
    log: Location
    stem: str
    staging: Path  # this log's folder; emptied first (with dataset_url, a temporary one is made)
    preset: Preset
    prompts: PromptSet
    weights: WeightsSource
    device: str = "cpu"
    formats: frozenset[str] = frozenset({"png"})
    every_s: float | None = None
    stride: int = 1
    camera: str = "all"  # --camera: every camera, or the one so named
    lidar: tuple[str, ...] | None = None  # scans to label (frames.scans): None every point cloud, () none
    lidar_max_gap_ms: float = 75.0
    dataset_url: str | None = None  # a dataset in object storage: the worker uploads the log there

    def __post_init__(self) -> None:
        # the stem names folders in the dataset: ".." or "a/b" would write (and delete) outside it
        if not is_safe_stem(self.stem):
            raise UsageError(f"{self.log}: {self.stem!r} is not a safe log name (use safe_stem)")


@dataclass(frozen=True)
class LogResult:
    """One log's outcome in a label job.

    Attributes:
        stem: The log's name in the dataset.
        status: ``done``, or ``failed`` (``error`` says why).
        frames: Frames labelled into the dataset.
        seconds: The time the log took.
        error: A failed log's one-line error; None when done.
        warnings: What the frame reader warned of.
    """

    stem: str
    status: LogStatus
    frames: int = 0
    seconds: float = 0.0
    error: str | None = None
    warnings: tuple[str, ...] = field(default_factory=tuple)
    outputs: tuple[str, ...] = ()  # uploaded to a dataset in object storage: the layout paths written


def label_log(
    task: LogTask, encoders: EncoderSet | None = None, progress: Progress = no_progress
) -> LogResult:
    """Label one log; any failure is returned as a ``failed`` result with its one-line error.
    ``progress`` is told of each frame the models see (``otas_logs.progress``)."""
    start = time.perf_counter()
    local = None
    if task.dataset_url is not None:  # labelled here, uploaded from here: the nodes share no folder
        local = Path(tempfile.mkdtemp(prefix="otas-label-"))
        task = dataclasses.replace(task, staging=local / task.stem)
    outputs: tuple[str, ...] = ()
    try:
        if task.staging.exists():
            shutil.rmtree(task.staging)
        frames, warnings = _label(task, encoders or _encoders_for(task), progress)
        if task.dataset_url is not None:
            outputs = upload_staged_log(task.dataset_url, task.stem, task.staging, log_paths(task.stem))
    except Exception as err:  # a failing log must not stop the others: record it
        shutil.rmtree(task.staging, ignore_errors=True)  # its own folder: no half log left behind
        message = f"{type(err).__name__}: {err}".splitlines()[0] if str(err) else type(err).__name__
        if not _is_expected(err):
            message += f" ({traceback.extract_tb(err.__traceback__)[-1].name})"
        return LogResult(task.stem, "failed", seconds=time.perf_counter() - start, error=message)
    finally:
        if local is not None:
            shutil.rmtree(local, ignore_errors=True)
    return LogResult(task.stem, "done", frames, time.perf_counter() - start, None, warnings, outputs)


def _is_expected(err: Exception) -> bool:

    return isinstance(err, OtasError)


def _encoders_for(task: LogTask) -> EncoderSet:

    key = (json.dumps(task.preset.to_dict(), sort_keys=True), task.weights, task.device)
    if key not in _ENCODERS:
        runtime = Runtime(resolve_device(task.device), task.preset.runtime.precision)
        _ENCODERS.clear()
        _ENCODERS[key] = build_encoders(task.preset, task.weights, runtime, warn=False)
    return _ENCODERS[key]


def _reader_options(task: LogTask, lidar: bool) -> ReaderOptions:
    # every camera (or --camera's); colour only unless scans are labelled: 2D labels need no depth
    # or poses, and a scan's points meet a frame through its pose, hidden ones found by its depth
    depth = None if lidar else ""
    return ReaderOptions(camera=task.camera, depth_topic=depth, with_pose=lidar, stride=task.stride)


def _label(task: LogTask, encoders: EncoderSet, progress: Progress) -> tuple[int, tuple[str, ...]]:
    """Both paths run the models once per frame; with ``mcap`` the annotate job does it and hands
    each frame's labels over, so the annotated MCAP holds every frame the stride keeps."""

    select = _Spacing(task.every_s)
    summary = inspect_log(task.log)
    lidar = resolve_lidar_topics(task.log, summary.topics, task.lidar)
    options = _reader_options(task, bool(lidar.topics))
    point_options = PointLabelOptions(max_gap_ms=task.lidar_max_gap_ms)
    if "mcap" in task.formats:  # annotate's own reader: the log is opened once
        request = AnnotateRequest(
            task.log,
            task.staging / "annotated" / f"{task.stem}.mcap",
            lidar=lidar.topics,
            point_labels=point_options,
        )
        opened = open_annotate_input(request, task.prompts, options, summary=summary)
        out = _DatasetWriter(task, [c.camera for c in opened.reader.cameras])
        warnings = _annotated_mcap(
            task,
            encoders,
            lambda f, labels: out.add(f, labels) if select(f) else None,
            progress,
            opened,
            on_scan=out.add_scan,
        )
    else:
        reader = FrameReader(task.log, options, summary=summary)
        reader.report.warnings.extend(lidar.warnings)
        out = _DatasetWriter(task, [c.camera for c in reader.cameras])
        scans = _scan_labelling(task, lidar.topics, reader, point_options, out)
        warnings = _label_frames(task, reader, encoders, out, select=select, progress=progress, scans=scans)
    out.finish()
    return len(out.rows), warnings


def _scan_labelling(
    task: LogTask,
    topics: tuple[str, ...],
    reader: FrameReader,
    options: PointLabelOptions,
    out: _DatasetWriter,
) -> ScanLabelling:

    cameras = [c.camera for c in reader.cameras]

    return ScanLabelling.start(
        task.log, topics, cameras, options, lambda scan, _log_ns: out.add_scan(scan), pose=pose_source(reader)
    )


def _label_frames(
    task: LogTask,
    reader: FrameReader,
    encoders: EncoderSet,
    out: _DatasetWriter,
    *,
    select: _Spacing,
    progress: Progress,
    scans: ScanLabelling,
) -> tuple[str, ...]:

    pipeline = Otas2D(task.preset, encoders, task.prompts)
    with progress(None, f"label {task.stem}") as advance:

        def selected() -> Iterator[Frame]:
            for frame in reader:
                if select(frame):
                    advance()
                    yield frame

        size = task.preset.runtime.batch_size  # several cameras: their frames share batches
        for batch in camera_batches(selected(), size, len(reader.cameras)):
            result = pipeline.run([f.rgb for f in batch])
            for frame, seg in zip(batch, result.segmentations or [], strict=True):
                out.add(frame, seg.labels)
                scans.frame(frame, seg)
        scans.finish()
    return tuple(reader.report.warnings)


class _Spacing:
    """--every-s: at most one frame per interval of header stamps, for each camera; a stamp going
    backwards (a clock reset, joined logs) restarts the spacing."""

    def __init__(self, every_s: float | None) -> None:
        self.every_ns = None if every_s is None else every_s * 1e9
        self.last_ns: dict[str, int] = {}

    def __call__(self, frame: Frame) -> bool:
        stamp, last = frame.stamp_ns, self.last_ns.get(frame.camera)
        if self.every_ns is not None and last is not None and 0 <= stamp - last < self.every_ns:
            return False
        self.last_ns[frame.camera] = stamp
        return True


class _DatasetWriter:
    """A log's images, masks, manifest rows and COCO annotations, in its staging folder."""

    def __init__(self, task: LogTask, cameras: list[str]) -> None:

        self.task = task
        # one camera: its files straight in the log's folders; several: a folder per camera
        self.folders = {c: "" for c in cameras} if len(cameras) == 1 else camera_keys(cameras)
        kinds = ("images", "masks", "labels") if "yolo" in task.formats else ("images", "masks")
        for kind in kinds:
            for folder in self.folders.values() or [""]:
                (task.staging / kind / task.stem / folder).mkdir(parents=True, exist_ok=True)
        self.coco = _Coco(task.prompts) if "coco" in task.formats else None
        self.cvat = CvatXml(task.prompts, task.stem) if "cvat" in task.formats else None
        self.studio = None
        if "labelstudio" in task.formats:
            version = f"otas-logs {__version__}: {task.preset.name}, {task.weights.describe()} weights"
            self.studio = LabelStudioTasks(task.prompts, version)
        self.rows: list[dict] = []
        self.names: set[str] = set()
        self.selected: set[tuple[str, int]] = set()  # (camera, stamp) of the frames in the dataset
        self.scan_rows: list[dict] = []
        self._kitti: dict[str, SemanticKittiWriter] = {}

    def add_scan(self, labelled: LabelledScan) -> None:
        """A scan labelled from at least one of the dataset's frames, as a SemanticKITTI scan."""

        if not any(view in self.selected for view in labelled.views):
            return
        scan = labelled.scan
        folder = f"lidar/{self.task.stem}/{lidar_folder_key(scan.topic)}"
        if scan.topic not in self._kitti:
            self._kitti[scan.topic] = SemanticKittiWriter(self.task.staging / folder, self.task.prompts)
        points, labels = self._kitti[scan.topic].add(labelled)
        counts = np.bincount(labelled.labels.label, minlength=len(self.task.prompts.classes) + 1)
        self.scan_rows.append(
            {
                "kind": "scan",
                "log": self.task.stem,
                "topic": scan.topic,
                "stamp_ns": scan.stamp_ns,
                "points": f"{folder}/{points}",
                "labels": f"{folder}/{labels}",
                "count": len(labelled.labels.label),
                "seen": labelled.labels.seen,
                "cameras": {camera: stamp for camera, stamp in labelled.views},
                "points_per_class": {
                    c.name: int(counts[i + 1]) for i, c in enumerate(self.task.prompts.classes)
                },
            }
        )

    def add(self, frame: Frame, labels: np.ndarray) -> None:
        import cv2  # noqa: PLC0415

        labels = np.asarray(labels, dtype=np.uint8)
        stamp = frame.stamp_ns
        self.selected.add((frame.camera, stamp))
        folder = "/".join(p for p in (self.task.stem, self.folders.get(frame.camera, "")) if p)
        name = self._name(f"{folder}/{stamp}")
        image_rel, mask_rel = f"images/{folder}/{name}.jpg", f"masks/{folder}/{name}.png"
        image_path, mask_path = self.task.staging / image_rel, self.task.staging / mask_rel
        bgr = cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR)
        if not (
            cv2.imwrite(str(image_path), bgr, [cv2.IMWRITE_JPEG_QUALITY, 95])
            and cv2.imwrite(str(mask_path), labels)
        ):
            raise OSError(f"{image_path.parent}: cannot write the frame's image or mask (disk full?)")
        if "yolo" in self.task.formats:  # Ultralytics: images/... -> labels/....txt
            lines = yolo_lines(labels, len(self.task.prompts.classes))
            (self.task.staging / f"labels/{folder}/{name}.txt").write_text("".join(f"{x}\n" for x in lines))
        counts = np.bincount(labels.reshape(-1), minlength=256)
        self.rows.append(
            {
                "log": self.task.stem,
                "camera": frame.camera,
                "stamp_ns": stamp,
                "image": image_rel,
                "mask": mask_rel,
                "width": int(labels.shape[1]),
                "height": int(labels.shape[0]),
                "pixels": {c.name: int(counts[i + 1]) for i, c in enumerate(self.task.prompts.classes)},
            }
        )
        if self.coco is not None:
            self.coco.add(self.rows[-1], labels)
        if self.cvat is not None:
            self.cvat.add(image_rel, labels)
        if self.studio is not None:
            self.studio.add(image_rel, labels, stamp, frame.camera)

    def _name(self, path: str) -> str:
        """``<folder>/<stamp>``'s file name: the stamp, or ``<stamp>-<n>`` for its n-th repeat in
        its folder: logs do repeat header stamps, and a shared name would overwrite a frame's files
        and give two manifest rows one image."""
        folder, _, stamp = path.rpartition("/")
        name, repeat = stamp, 0
        while f"{folder}/{name}" in self.names:
            repeat += 1
            name = f"{stamp}-{repeat}"
        self.names.add(f"{folder}/{name}")
        return name

    def finish(self) -> None:
        staging = self.task.staging
        self._contact_sheet()
        if self.coco is not None:
            (staging / "coco").mkdir()
            (staging / "coco" / f"{self.task.stem}.json").write_text(json.dumps(self.coco.to_json()))
        if self.cvat is not None:
            (staging / "cvat").mkdir()
            (staging / "cvat" / f"{self.task.stem}.xml").write_text(self.cvat.text(), encoding="utf-8")
        if self.studio is not None:
            (staging / "label_studio").mkdir()
            (staging / "label_studio" / f"{self.task.stem}.json").write_text(
                self.studio.text(), encoding="utf-8"
            )
        for writer in self._kitti.values():
            writer.finish()
        with open(staging / "manifest.jsonl", "w", encoding="utf-8") as out:
            out.writelines(json.dumps(r, sort_keys=True) + "\n" for r in [*self.rows, *self.scan_rows])

    def _contact_sheet(self) -> None:
        """From the frames already written (no frame is kept in memory for it)."""
        import cv2  # noqa: PLC0415

        rows = [self.rows[i] for i in sample_indices(len(self.rows))]
        staging = self.task.staging
        rgbs = [cv2.cvtColor(_read(staging / r["image"], cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB) for r in rows]
        labels = [_read(staging / r["mask"], cv2.IMREAD_UNCHANGED) for r in rows]
        sheet = contact_sheet(rgbs, labels, self.task.prompts)
        path = staging / "contact_sheets" / f"{self.task.stem}.png"
        path.parent.mkdir()
        if not cv2.imwrite(str(path), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR)):
            raise OSError(f"{path}: cannot write the contact sheet (disk full?)")


def _read(path: Path, flags: int) -> np.ndarray:
    import cv2  # noqa: PLC0415

    image = cv2.imread(str(path), flags)
    if image is None:
        raise OSError(f"{path}: cannot read back the frame just written")
    return np.asarray(image)


def _annotated_mcap(
    task: LogTask,
    encoders: EncoderSet,
    on_labels: Callable[[Frame, np.ndarray], None],
    progress: Progress,
    opened: AnnotateInput,
    *,
    on_scan: Callable[[LabelledScan], None],
) -> tuple[str, ...]:

    report = annotate(
        opened.request,
        task.preset,
        encoders,
        task.prompts,
        on_labels=on_labels,
        on_scan=on_scan,
        progress=progress,
        opened=opened,
    )
    return tuple(report.read.warnings) if report.read is not None else ()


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
                "camera": row["camera"],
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

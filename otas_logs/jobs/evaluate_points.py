"""``otas-logs eval --format log --points``: LiDAR point labels from the cameras, scored per point;
``--format semantickitti``: ``label``'s LiDAR files against SemanticKITTI / RELLIS-3D label files.

The log's frames go through OTAS 2D and its scans are labelled from them as ``annotate`` does
(``jobs.scan_labels``); each labelled scan is scored against the ground-truth classes of its points
(a PointCloud2 with a ``label`` field, the same points in the same order, matched by stamp; ids
named by the log's ``semantic_classes``). Points no camera sees are not scored, and counted: the
report says what share of the points was labelled at all.
"""

from __future__ import annotations

import itertools
import time
from pathlib import Path

import numpy as np

from otas_logs.config.label_ids import IGNORE_ID, NO_CLASS_ID
from otas_logs.config.preset import Preset
from otas_logs.errors import InputLogError, UsageError
from otas_logs.eval.datasets import log_class_lookup
from otas_logs.eval.metrics import ClassMetrics, SegmentationScores
from otas_logs.eval.point_files import class_lookup, label_pairs, ontology, predicted_classes, read_pairs
from otas_logs.eval.report import EvalRun
from otas_logs.frames.options import ReaderOptions
from otas_logs.frames.reader import FrameReader, camera_batches
from otas_logs.frames.scans import ScanReader
from otas_logs.jobs.map_labels import VoxelLabels
from otas_logs.jobs.scan_labels import ScanLabeller, pose_source
from otas_logs.models.build import EncoderSet
from otas_logs.sources.messages import open_message_stream
from otas_logs.sources.pointcloud import decode_point_cloud
from otas_logs.sources.raw_messages import mcap_extras
from otas_logs.stages.pipeline import Otas2D
from otas_logs.stages.point_labels import LabelledScan, PointLabelOptions
from otas_logs.stages.prompting import PromptSet

__all__ = [
    "evaluate_label_files",
    "evaluate_points",
    "lidar_truth_topics",
    "mean_iou",
    "point_truth_by_stamp",
]


def lidar_truth_topics(path: Path) -> tuple[str, str] | None:
    """The sample's scan topic and its per-point ground truth, from its ``otas_sample`` metadata."""

    try:
        metadata, _ = mcap_extras(path)
    except Exception:  # not an MCAP, or no metadata: the topics must be named
        return None
    for record in metadata:
        if record.name == "otas_sample" and "lidar_topic" in record.metadata:
            return record.metadata["lidar_topic"], record.metadata["lidar_truth_topic"]
    return None


def point_truth_by_stamp(path: Path, topic: str, lookup: np.ndarray) -> dict[int, np.ndarray]:
    """Each ground-truth cloud's ``label`` field (low 16 bits) by header stamp, mapped by ``lookup``."""
    truth: dict[int, np.ndarray] = {}
    for message in open_message_stream(path, [topic]):
        cloud = decode_point_cloud(message.decoded(), topic, extra_fields=("label",))
        if "label" not in cloud.extra:
            raise InputLogError(f"{path}: {topic} has no 'label' field: not per-point ground truth")
        ids = cloud.extra["label"].astype(np.int64) & 0xFFFF
        truth[cloud.stamp_ns] = np.where(
            ids < len(lookup), lookup[np.minimum(ids, len(lookup) - 1)], IGNORE_ID
        )
    if not truth:
        raise InputLogError(f"{path}: no messages on the ground-truth topic {topic!r}")
    return truth


def evaluate_points(
    path: Path,
    preset: Preset,
    encoders: EncoderSet,
    prompts: PromptSet,
    *,
    lidar_topic: str,
    truth_topic: str,
    camera: str | None = None,
    max_frames: int | None = None,
    options: PointLabelOptions | None = None,
    lidar_map: Path | None = None,
) -> EvalRun:
    """Score the point labels of ``lidar_topic``'s scans against ``truth_topic``; ``lidar_map``:
    labelled from that map of the log instead of the frames."""
    lookup = log_class_lookup(path, prompts)
    truth = point_truth_by_stamp(path, truth_topic, lookup)
    reader = FrameReader(path, ReaderOptions(camera=camera))
    cameras = [c.camera for c in reader.cameras]
    voxels = None
    if lidar_map is not None:
        voxels = VoxelLabels.from_map(lidar_map, prompts, encoders.text, encoders.language.model_id)
    scans = ScanReader(path, [lidar_topic], pose=pose_source(reader))
    labeller = ScanLabeller(iter(scans), cameras, options, voxels)
    pipeline = Otas2D(preset, encoders, prompts, full_similarity=True)
    scores = SegmentationScores((*prompts.class_names, "other"))
    counted = _Coverage(labeller.report.seen_by)
    model_seconds = 0.0
    for batch in camera_batches(
        itertools.islice(reader, max_frames), preset.runtime.batch_size, len(cameras)
    ):
        start = time.perf_counter()
        result = pipeline.run([f.rgb for f in batch])
        model_seconds += time.perf_counter() - start
        for frame, seg in zip(batch, result.segmentations or [], strict=True):
            for labelled in labeller.add(frame, seg):
                counted.score(labelled, truth, scores, path)
    for labelled in labeller.finish():
        counted.score(labelled, truth, scores, path)
    metrics = tuple(scores.result(prompts.class_names))
    if counted.scans == 0:
        raise UsageError(
            f"{path}: no scan on {lidar_topic} had a camera frame within the gap and ground truth"
        )
    return EvalRun(
        f"{preset.name} (LiDAR points{', from the map' if voxels is not None else ''})",
        path.name,
        "log-points",
        counted.scans,
        model_seconds,
        metrics,
        encoders.weights.is_random,
        notes=(counted.describe(), mean_iou(metrics)),
    )


def mean_iou(metrics: tuple[ClassMetrics, ...]) -> str:
    """mIoU: the mean of the pooled IoU of the classes the ground truth has."""
    present = [m for m in metrics if m.tp + m.fn > 0]
    if not present:
        return "mIoU: no class of the ground truth among the points scored"
    value = 100.0 * sum(m.pooled["iou"] for m in present) / len(present)
    names = ", ".join(m.name for m in present)
    return f"mIoU {value:.2f}% over the {len(present)} classes the ground truth has ({names})"


class _Coverage:
    def __init__(self, seen_by: str) -> None:
        self.scans = self.points = self.seen = 0
        self.seen_by = seen_by

    def score(
        self, labelled: LabelledScan, truth: dict[int, np.ndarray], scores: SegmentationScores, path: Path
    ) -> None:
        scan = labelled.scan
        gt = truth.get(scan.stamp_ns)
        if gt is None:
            return
        if len(gt) != len(labelled.labels.label):
            raise InputLogError(
                f"{path}: the ground truth of the scan at {scan.stamp_ns} has {len(gt)} points, the scan "
                f"{len(labelled.labels.label)} (after dropping points without a return)"
            )
        seen = labelled.labels.view >= 0
        label = labelled.labels.label.astype(np.int64)
        predicted = np.where(label > 0, label - 1, NO_CLASS_ID).astype(np.uint8)
        scores.add(predicted[None], np.where(seen, gt, IGNORE_ID).astype(np.uint8)[None])
        self.scans += 1
        self.points += len(gt)
        self.seen += int(seen.sum())

    def describe(self) -> str:
        share = 100.0 * self.seen / self.points if self.points else 0.0
        return (
            f"{self.scans} scans, {self.points} points: {self.seen} ({share:.1f}%) {self.seen_by} and "
            f"scored; {self.points - self.seen} unlabelled, not scored"
        )


def evaluate_label_files(
    predicted: Path, truth: Path, *, ontology_name: str, class_map: dict[str, list[int]] | None = None
) -> EvalRun:
    """``eval --format semantickitti``: a ``label`` LiDAR folder against ground-truth label files."""
    pairs = label_pairs(predicted, truth)
    names = pairs.class_names
    lookup = class_lookup(names, ontology(ontology_name), class_map or {})
    scores = SegmentationScores((*names, "other"))
    points = seen = 0
    for _, ours, theirs in read_pairs(pairs):
        predicted_ids = predicted_classes(ours, len(names))
        unseen = predicted_ids == IGNORE_ID
        scores.add(predicted_ids[None], np.where(unseen, IGNORE_ID, lookup[theirs])[None])
        points += len(ours)
        seen += int((~unseen).sum())
    share = 100.0 * seen / points if points else 0.0
    metrics = tuple(scores.result(names))
    notes = [
        mean_iou(metrics),
        f"{len(pairs.pairs)} scans, {points} points: {seen} ({share:.1f}%) labelled and scored; "
        f"{points - seen} unlabelled (no camera saw them), not scored",
    ]
    if pairs.unmatched:
        notes.append(f"{pairs.unmatched} predicted scans have no ground truth in {truth}")
    return EvalRun(
        "label files",
        predicted.name,
        f"semantickitti ({ontology_name})",
        len(pairs.pairs),
        0.0,
        metrics,
        False,
        notes=tuple(notes),
    )

"""``otas-logs eval``: OTAS 2D over a dataset with ground truth, scored per class; several presets
side by side with their model frames/s."""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from otas_logs.config.label_ids import NO_CLASS_ID
from otas_logs.config.preset import Preset, SpatialConfig
from otas_logs.errors import InputLogError
from otas_logs.eval.datasets import EvalProtocol, ground_truth_by_stamp, log_class_lookup
from otas_logs.eval.metrics import SegmentationScores
from otas_logs.eval.report import CameraMetrics, EvalRun
from otas_logs.eval.sweep import ThresholdSweep
from otas_logs.eval.voxel_truth import VoxelVotes
from otas_logs.frames.options import ReaderOptions
from otas_logs.frames.reader import FrameReader, camera_batches, same_size_batches
from otas_logs.models.build import EncoderSet
from otas_logs.stages.pipeline import Otas2D
from otas_logs.stages.prompting import PromptSet
from otas_logs.stages.spatial import OtasSpatial
from otas_logs.stages.voxel_scores import score_voxels

__all__ = ["evaluate", "evaluate_map"]


def evaluate(
    protocol: EvalProtocol,
    preset: Preset,
    encoders: EncoderSet,
    *,
    config: str,
    dataset: str,
    max_frames: int | None = None,
    on_frame: Callable[[], None] | None = None,
    sweep: bool = False,
) -> EvalRun:
    """Score every sample of ``protocol`` (up to ``max_frames``) with ``preset``.

    Args:
        protocol: The dataset's samples with their ground truth, its classes and prompts.
        preset: The preset the masks follow; its ``runtime.batch_size`` frames make a batch.
        encoders: The models.
        config: The run's name in the report (the preset's name).
        dataset: The dataset's name in the report.
        max_frames: At most this many samples; None: all.
        on_frame: Called after each sample is scored.
        sweep: Also score the masks of every threshold of :data:`SWEEP_THRESHOLDS` from the same
            similarity maps.

    Returns:
        The scores per class (pooled, and per camera with several), frames and model seconds, and
        the sweep when asked for.
    """
    prompts = protocol.prompts
    bilinear = prompts.upsampling != "nearest"  # its sweep thresholds the image-sized maps
    pipeline = Otas2D(preset, encoders, prompts, full_similarity=sweep and bilinear)
    scores = SegmentationScores(protocol.class_names)
    sweeper = (
        ThresholdSweep(prompts, protocol.class_names, protocol.reported, protocol.predicted_classes)
        if sweep
        else None
    )
    by_camera: dict[str, SegmentationScores] = {}  # --format log with several cameras
    model_seconds = 0.0
    size = preset.runtime.batch_size
    # several cameras (--format log --camera all): their frames share batches, one size each
    for batch in camera_batches(itertools.islice(protocol.samples, max_frames), size, protocol.cameras):
        start = time.perf_counter()
        result = pipeline.run([s.rgb for s in batch])
        model_seconds += time.perf_counter() - start
        for sample, seg in zip(batch, result.segmentations or [], strict=True):
            predicted = protocol.predicted_classes(np.asarray(seg.labels))
            scores.add(predicted, sample.truth)
            if sample.camera:
                own = by_camera.setdefault(sample.camera, SegmentationScores(protocol.class_names))
                own.add(predicted, sample.truth)
            if sweeper is not None:
                sweeper.add(seg, sample.truth)
            if on_frame is not None:
                on_frame()
    return EvalRun(
        config,
        dataset,
        protocol.name,
        scores.frames,
        model_seconds,
        tuple(scores.result(protocol.reported)),
        encoders.weights.is_random,
        None if sweeper is None else sweeper.result(),
        tuple(
            CameraMetrics(name, s.frames, tuple(s.result(protocol.reported)))
            for name, s in sorted(by_camera.items())
        ),
    )


def evaluate_map(
    path: Path,
    preset: Preset,
    encoders: EncoderSet,
    prompts: PromptSet,
    *,
    gt_topic: str,
    max_frames: int | None = None,
) -> EvalRun:
    """``--3d``: map the log (OTAS Spatial) and score its voxel labels against ground-truth voxels.

    A voxel's ground truth is the class most of the ground-truth cells that land in it voted for.

    Args:
        path: The log, with depth, poses and ground-truth label images.
        preset: The preset the map follows (its ``spatial`` settings, the defaults without them).
        encoders: The models.
        prompts: The classes, named as the log's ``semantic_classes`` metadata names them.
        gt_topic: The topic of the ground-truth label images.
        max_frames: At most this many frames mapped (of those with ground truth, depth and a pose);
            None: all.

    Returns:
        The map's scores per class (the whole map as one frame, ``other`` the voxels of no class),
        frames mapped and the mapping seconds.

    Raises:
        InputLogError: No frame has ground truth, depth and a pose, or the log names no
            ``semantic_classes``.
        UsageError: A class of ``prompts`` is not in the log's ``semantic_classes``.
    """

    truth = ground_truth_by_stamp(path, gt_topic, log_class_lookup(path, prompts))
    spatial = preset.spatial or SpatialConfig()
    names = (*prompts.class_names, "other")
    votes = VoxelVotes(len(names), preset.alignment.grid_size, spatial.max_depth_m, spatial.cell_depth)
    frames = 0
    with OtasSpatial(preset, encoders) as pipeline:  # spills, if at all, to the system's temporary folder
        usable = (
            f
            for f in FrameReader(path, ReaderOptions())
            if f.stamp_ns in truth and f.depth_m is not None and f.world_from_camera is not None
        )
        for batch in same_size_batches(itertools.islice(usable, max_frames), preset.runtime.batch_size):
            pipeline.add(batch)
            votes.add(batch, [truth[f.stamp_ns] for f in batch])
            frames += len(batch)
        if frames == 0:
            raise InputLogError(f"{path}: no frame with ground truth, depth and a pose to map")
        voxels = pipeline.finish()
    labels = score_voxels(voxels.features, prompts, encoders.text).labels.cpu().numpy()
    predicted = np.where(labels > 0, labels - 1, NO_CLASS_ID).astype(np.uint8)
    scores = SegmentationScores(names)
    scores.add(predicted[None], votes.labels_for(voxels)[None])  # the whole map as one "frame"
    seconds = sum(pipeline.times.seconds.values())
    return EvalRun(
        f"{preset.name} (3D)",
        path.name,
        "log-3d",
        frames,
        seconds,
        tuple(scores.result(prompts.class_names)),
        encoders.weights.is_random,
    )

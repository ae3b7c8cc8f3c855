"""``otas-logs prompt``: new prompts over an annotated log, from its ``/otas/tokens`` alone.

No DINO or CLIP image pass: each frame's stored label map and pooled vectors are scored against
the new prompts with the text encoder, then upsampled and thresholded exactly as ``annotate`` does.
Everything else of the input is copied; its old mask, similarity, label and overlay topics are
replaced by the new ones. With ``rrd``, a Rerun recording like annotate's is written too, from the
camera frames the annotated log still holds (``reprompt_frames``).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from otas_logs.config.preset import Preset, RefineConfig
from otas_logs.errors import InputLogError, InputNotFoundError
from otas_logs.formats.annotated import PREFIX, FrameAnnotation
from otas_logs.formats.annotated_cameras import StoredCamera
from otas_logs.formats.annotated_frames import RecordingFrames
from otas_logs.formats.annotated_log import (
    AnnotatedLog,
    CopyFeed,
    TokenFrame,
    same_shape_groups,
)
from otas_logs.formats.provenance import (
    PROVENANCE_RECORD,
    Provenance,
    run_provenance,
)
from otas_logs.models.preprocess import to_image_batch
from otas_logs.models.protocols import MaskRefiner, TextEncoder
from otas_logs.models.weights import WeightsSource
from otas_logs.progress import Progress
from otas_logs.sinks.annotation_writer import AnnotationWriter, WriteCounts, copy_extras
from otas_logs.sinks.job_outputs import JobOutputs
from otas_logs.sinks.rerun_recording import RerunRecording
from otas_logs.stages.pipeline import ScoredBatch, score_alignment
from otas_logs.stages.prompting import PromptSet
from otas_logs.storage.objects import exists
from otas_logs.writers.atomic import check_job_outputs
from otas_logs.writers.mcap_ros2 import Ros2McapWriter

__all__ = ["PromptReport", "PromptRequest", "reprompt"]


@dataclass(frozen=True)
class PromptRequest:
    """What :func:`reprompt` reads and writes (``otas-logs prompt``).

    Attributes:
        annotated: The annotated MCAP, an ``otas-logs annotate`` output with ``/otas/tokens``.
        out: The re-prompted MCAP to write.
        overwrite: Whether existing outputs may be replaced.
        batch_size: Frames per batch; small batches keep the writer thread busy from the first frames on.
        passthrough: Copy every message of the log but its old annotations; False: only the cameras'
            colour, camera info and tokens besides the new annotations.
        rrd: Also a Rerun recording of the new annotations here; None: none.
    """

    annotated: Path
    out: Path
    overwrite: bool = False
    batch_size: int = 8  # small batches keep the writer thread busy from the first frames on
    passthrough: bool = True  # False: only the camera stream, the tokens and the new annotations
    rrd: Path | None = None  # also a Rerun recording of the new annotations here


@dataclass
class PromptReport:
    out: Path
    rrd: Path | None = None
    frames: int = 0
    camera_frames: int = 0  # recording entries with the reader's frame (depth, pose), the rest 2D only
    seconds: float = 0.0
    counts: WriteCounts = field(default_factory=WriteCounts)
    warnings: list[str] = field(default_factory=list)

    def describe(self) -> str:
        fps = self.frames / self.seconds if self.seconds else 0.0
        return (
            f"re-prompted {self.frames} frames in {self.seconds:.2f} s ({fps:.1f} frames/s)\n"
            f"wrote {self.out}: {self.counts.passthrough} messages copied, "
            f"{sum(self.counts.annotations.values())} new annotation messages"
        ) + (
            ""
            if self.rrd is None
            else f"\nwrote {self.rrd}: {self.camera_frames} of {self.frames} frames with their camera frame"
        )


def reprompt(
    request: PromptRequest,
    preset: Preset,
    text: TextEncoder,
    prompts: PromptSet,
    *,
    weights: WeightsSource,
    refiner: MaskRefiner | None = None,
    progress: Progress | None = None,
) -> PromptReport:
    """New prompts on an annotated log's stored tokens, with ``text`` (and ``refiner``) alone.

    Args:
        request: The annotated log and the outputs.
        preset: The preset the scores follow (the annotating one, as :func:`resolve_models` gives).
        text: The text encoder; it must be the one that annotated.
        prompts: The new classes.
        weights: Where ``text`` and ``refiner`` took their weights from (recorded; random says so).
        refiner: SAM 2.1 refinement of the new masks, or None.
        progress: Where frames done are reported.

    Returns:
        What was written, frames and counts.

    Raises:
        InputNotFoundError: The log does not exist.
        InputLogError: It is not an annotated log of this text encoder, or is damaged.
        OutputExistsError: An output exists and ``request.overwrite`` is False.
    """
    if not exists(request.annotated):
        raise InputNotFoundError(f"{request.annotated}: log not found")
    check_job_outputs(request.annotated, [request.out, request.rrd], overwrite=request.overwrite)
    log = AnnotatedLog.open(request.annotated)
    source, cameras = log.provenance, list(log.cameras)  # every camera is re-prompted
    random = weights.is_random
    provenance = Provenance(
        {
            **run_provenance(command="prompt", preset=preset, prompts=prompts, random_weights=random),
            "language_model": text.model_id,
            "refiner_model": refiner.model_id if refiner is not None else "none",
            "weights": weights.describe(),
            "random_weights": random,
            "input_file": request.annotated.name,
            **_camera_provenance(source, cameras),
            "source_provenance": source.as_dict(),
        }
    )
    topics = {c.name: c.topics(prompts) for c in cameras}
    tokens = {c.tokens for c in cameras}
    keep = _keeper(cameras, passthrough=request.passthrough)
    report = PromptReport(out=request.out, rrd=request.rrd, warnings=_scan_warnings(source))
    start = time.perf_counter()
    source_log = log.reader(keep)
    with JobOutputs(provenance, overwrite=request.overwrite, progress=progress) as outputs:
        frames: dict[str, RecordingFrames] = {}
        if request.rrd is not None:  # the readers are built first: a log without a camera fails at once
            for c in cameras:  # one reader per camera, each matched to its camera's tokens
                frames[c.name] = RecordingFrames(
                    request.annotated, c.reader_topics, log.topics, camera=c.name
                )
                outputs.callback(frames[c.name].close)
        stream = outputs.open(request.out)
        recording = outputs.recording(
            request.rrd, RerunRecording, prompts=prompts, cameras=[c.name for c in cameras]
        )
        advance = outputs.progress(None, "prompt")
        mcap = Ros2McapWriter(stream)
        for cid in sorted(source_log.kept):  # the input's ids, which its copied chunks refer to
            mcap.add_foreign_topic(source_log.channels[cid], channel_id=cid)
        feed = CopyFeed()
        writer = AnnotationWriter(
            mcap,
            iter(feed),
            topics=topics,
            prompts=prompts,
            language_model=text.model_id,
            recording=recording,
            keep_topic=keep,
            on_frame=advance,
            write_tokens=False,
            queue_size=2 * request.batch_size,  # the writer works through one batch while the next is read
        )
        outputs.callback(writer.abort)
        outputs.callback(feed.close)  # before the abort: a writer waiting on the feed is released
        expected = (text.model_id, text.embed_dim)
        if refiner is None:  # small tensors: the second core is the writer's
            outputs.enter_context(_intra_op_threads(1))
        for batch in source_log.token_batches(
            feed, cameras, request.batch_size, expected, check_rgb=refiner is not None
        ):
            scored = _score(batch, prompts, text, refiner, preset.refine)
            for tf, (labels, sim, cells) in zip(batch, scored, strict=True):
                annotation = FrameAnnotation(
                    tf.stamp_ns,
                    tf.log_time_ns,
                    tf.frame_id,
                    tf.rgb_or_black(),
                    tf.alignment,
                    labels,
                    sim,
                    camera=tf.camera,
                )
                frame = frames[tf.camera].frame_for(tf) if frames else None
                # masks and similarity maps compressed here, the overlay drawn on the writer's thread
                # (and the recording: its heat maps from the d x d scores, as annotate's)
                writer.submit(frame, annotation, cells, writer.chunk_for(annotation))
            report.frames += len(batch)
        if report.frames == 0:
            listed = ", ".join(sorted(tokens))
            raise InputLogError(f"{request.annotated}: no {listed} messages (annotate the log first)")
        feed.close()
        report.counts = writer.close()
        copy_extras(mcap, request.annotated, skip=frozenset({PROVENANCE_RECORD}))
        for name, record in outputs.metadata().items():
            mcap.add_metadata(name, record)
        mcap.finish()
        if recording is not None:  # made together with the readers for --rrd
            recording.close()
            report.camera_frames = sum(f.matched for f in frames.values())
    report.seconds = time.perf_counter() - start
    return report


def _scan_warnings(source: Provenance) -> list[str]:
    """The annotated log's labelled scans are not carried over (they hold the old classes): said."""
    lidar = source.get("lidar")
    topics = lidar.get("topics") if isinstance(lidar, dict) else None
    if not isinstance(topics, dict) or not topics:
        return []
    labelled = ", ".join(str(t) for t in topics.values())
    return [
        f"the labelled scans ({labelled}) are left out: they hold the old classes and prompt does not "
        "label scans; `otas-logs annotate` on the original log labels them with new classes"
    ]


def _camera_provenance(source: Provenance, cameras: list[StoredCamera]) -> dict[str, Any]:
    """The cameras the output holds: the source's (their topics stay what they were)."""
    out: dict[str, Any] = {}
    if source.get("cameras") is not None:
        out["cameras"] = source["cameras"]
    if len(cameras) == 1:
        out["reader_topics"] = cameras[0].reader_topics or None
    return out


def _keeper(cameras: list[StoredCamera], *, passthrough: bool) -> Callable[[str], bool]:
    """Which input topics are copied: the tokens and everything not /otas/ (the old annotations
    go); without passthrough the cameras' colour, camera info and tokens only."""
    tokens = {c.tokens for c in cameras}
    streams = tokens | {t for c in cameras for t in (c.rgb, c.reader_topics.get("camera_info")) if t}
    if not passthrough:
        return streams.__contains__
    return lambda topic: topic in tokens or not topic.startswith(PREFIX + "/")


@contextlib.contextmanager
def _intra_op_threads(count: int) -> Iterator[None]:
    previous = torch.get_num_threads()
    torch.set_num_threads(count)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def _score(
    batch: list[TokenFrame],
    prompts: PromptSet,
    text: TextEncoder,
    refiner: MaskRefiner | None = None,
    refine: RefineConfig | None = None,
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Group frames of one size and grid, score them together (the same math as annotate): per
    frame (labels (H, W), normalised scores (C, H, W), normalised scores (C, d, d)).

    With a refiner, the frames that have their colour image are refined (with the ``binary_mask``
    prompt rule only those with at least one non-empty class mask, as annotate does).
    """
    out: list[tuple[np.ndarray, np.ndarray, np.ndarray] | None] = [None] * len(batch)
    for size, members in same_shape_groups(batch):
        labels = torch.from_numpy(np.stack([batch[i].alignment.labels for i in members]).astype(np.int64))
        pooled = torch.from_numpy(np.stack([batch[i].alignment.pooled for i in members]))
        scored = score_alignment(labels, pooled, prompts, text, image_size=(size[1], size[0]))
        label_maps = scored.labels
        if refiner is not None:
            config = refine or RefineConfig()
            label_maps = _refine(scored, [batch[i].rgb for i in members], refiner, config)
        label_np, full = label_maps.cpu().numpy(), scored.full.cpu().numpy()
        cells = scored.normalised.cpu().numpy()
        for j, i in enumerate(members):
            out[i] = (label_np[j], full[j], cells[j])
    scored_frames = [o for o in out if o is not None]
    assert len(scored_frames) == len(out), "every frame is in one group"
    return scored_frames


def _refine(
    scored: ScoredBatch, rgbs: list[np.ndarray | None], refiner: MaskRefiner, config: RefineConfig
) -> torch.Tensor:
    # frames without their colour image cannot be refined and keep the unrefined masks
    need: list[int] = []
    need_rgbs: list[np.ndarray] = []
    for j in range(scored.labels.shape[0]):
        rgb = rgbs[j]
        if rgb is not None and (config.mask_prompt != "binary_mask" or bool((scored.labels[j] > 0).any())):
            need.append(j)
            need_rgbs.append(rgb)
    if not need:
        return scored.labels
    index = torch.tensor(need)
    images = to_image_batch(need_rgbs, scored.full.device)
    refined = scored.labels.clone()
    refined[index] = scored.select(index).refined(images, refiner, config)
    return refined

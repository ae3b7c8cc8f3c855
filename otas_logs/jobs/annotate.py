"""``otas-logs annotate``: a log in; an annotated MCAP (and optionally a Rerun recording) out.

Three threads overlap: the frame reader (decoding), the model loop (this thread) and the writer
(passthrough copy, message encoding, JPEG overlays, the recording), joined by bounded queues.
Outputs are written under temporary names and renamed when complete.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from otas_logs.config.preset import Preset
from otas_logs.errors import UsageError
from otas_logs.formats.annotated import PREFIX, AnnotationTopics, FrameAnnotation, camera_topics
from otas_logs.formats.annotated_cameras import cameras_provenance
from otas_logs.formats.provenance import build_provenance
from otas_logs.formats.stored_map import map_provenance
from otas_logs.frames.lidar_topics import LidarTopics, resolve_lidar_topics
from otas_logs.frames.options import ReaderOptions
from otas_logs.frames.reader import FrameReader, size_groups, windows
from otas_logs.frames.records import Frame, ReadReport
from otas_logs.jobs.map_labels import VoxelLabels
from otas_logs.jobs.scan_labels import (
    ScanLabelling,
    ScanLabelReport,
    lidar_provenance,
    pose_source,
)
from otas_logs.models.build import EncoderSet
from otas_logs.progress import Progress, frames_to_expect
from otas_logs.sinks.annotation_writer import AnnotationWriter, WriteCounts, copy_extras
from otas_logs.sinks.foxglove_layout import LayoutTopics, layout_text
from otas_logs.sinks.job_outputs import JobOutputs
from otas_logs.sinks.labelled_scans import labelled_topic
from otas_logs.sinks.rerun_recording import RerunRecording
from otas_logs.sources.inspect import inspect_log
from otas_logs.sources.log_input import LogInput, LogLike
from otas_logs.sources.raw_messages import iter_raw_messages
from otas_logs.sources.summary import LogSummary
from otas_logs.stages.pipeline import FrameSegmentation, Otas2D
from otas_logs.stages.point_labels import LabelledScan, PointLabelOptions
from otas_logs.stages.prompting import PromptSet
from otas_logs.writers.atomic import checked_log_input
from otas_logs.writers.mcap_ros2 import Ros2McapWriter

__all__ = ["AnnotateInput", "AnnotateReport", "AnnotateRequest", "annotate", "open_annotate_input"]


@dataclass(frozen=True)
class AnnotateRequest:
    """What :func:`annotate` reads and writes (``otas-logs annotate``).

    Attributes:
        bag: The log: a path, or the parts of one split recording, read as one.
        out: The annotated MCAP to write.
        rrd: Also a Rerun recording here; None: none.
        passthrough: Copy every input message into ``out``; False: only the camera streams (colour
            images and camera info) besides the annotations.
        overwrite: Whether existing outputs may be replaced.
        batch_size: Frames per model batch; None: the preset's ``runtime.batch_size``.
        foxglove_layout: Also a Foxglove layout for ``out`` here; None: none.
        lidar: The point-cloud topics to label: None every point cloud (but those with a ``label``
            field already, and ``/otas/`` outputs), ``()`` none.
        point_labels: How scans are labelled from the camera frames.
        lidar_map: Label the scans from this ``otas-logs map`` of the log (map-consistent labels)
            instead of the frames; None: from the frames.
    """

    bag: LogLike  # a path, or the parts of one split recording
    out: Path
    rrd: Path | None = None
    passthrough: bool = True
    overwrite: bool = False
    batch_size: int | None = None  # None: the preset's runtime.batch_size
    foxglove_layout: Path | None = None  # also write a Foxglove layout for the output here
    lidar: tuple[str, ...] | None = None  # scans to label: None every point cloud (frames.scans), () none
    point_labels: PointLabelOptions = field(default_factory=PointLabelOptions)
    lidar_map: Path | None = None  # label the scans from this map of the log (map-consistent labels)


@dataclass
class AnnotateReport:
    """What :func:`annotate` did; :meth:`describe` says it in lines.

    Attributes:
        out: The annotated MCAP written.
        rrd: The Rerun recording written, or None.
        frames: Frames annotated.
        seconds: Wall time of the run.
        model_seconds: The models' share of it.
        counts: Input messages copied, and annotation messages per topic.
        read: The frame reader's report: what it used and skipped, its warnings.
        foxglove_layout: The Foxglove layout written, or None.
        per_camera: Frames annotated, by camera name.
        scans: What the scans' labelling did; None: no scan labelled.
    """

    out: Path
    rrd: Path | None
    frames: int = 0
    seconds: float = 0.0
    model_seconds: float = 0.0
    counts: WriteCounts = field(default_factory=WriteCounts)
    read: ReadReport | None = None
    foxglove_layout: Path | None = None
    per_camera: dict[str, int] = field(default_factory=dict)  # frames annotated, by camera name
    scans: ScanLabelReport | None = None  # None: no scan labelled

    def describe(self) -> str:
        fps = self.frames / self.seconds if self.seconds else 0.0
        lines = [
            f"annotated {self.frames} frames in {self.seconds:.1f} s ({fps:.2f} frames/s; "
            f"models {self.model_seconds:.1f} s)",
            f"wrote {self.out}: {self.counts.passthrough} input messages copied, "
            f"{sum(self.counts.annotations.values())} annotation messages "
            f"on {len(self.counts.annotations)} topics",
        ]
        if len(self.per_camera) > 1:
            lines.append("frames by camera: " + ", ".join(f"{c} {n}" for c, n in self.per_camera.items()))
        if self.rrd is not None:
            lines.append(f"wrote {self.rrd}")
        if self.foxglove_layout is not None:
            lines.append(f"wrote {self.foxglove_layout} (Foxglove: Layouts > Import from file)")
        if self.read is not None:
            lines.append(f"frames read: {self.read.describe()}")
        if self.scans is not None:
            lines.append(self.scans.describe())
        return "\n".join(lines)


@dataclass(frozen=True)
class AnnotateInput:
    """A run's checked input: the log, its summary, the reader of its cameras and their topics."""

    request: AnnotateRequest
    log: LogInput
    summary: LogSummary
    reader: FrameReader
    topics: dict[str, AnnotationTopics]  # camera name -> its annotation topics
    lidar: LidarTopics = field(default_factory=lambda: LidarTopics(()))


def open_annotate_input(
    request: AnnotateRequest,
    prompts: PromptSet | None,
    reader_options: ReaderOptions | None = None,
    *,
    summary: LogSummary | None = None,
) -> AnnotateInput:
    """Everything about the input that can be wrong, checked without models (the CLI calls it
    before loading them and hands the result to :func:`annotate`); ``summary``: the log's
    ``inspect_log``, when the caller has it."""
    outputs = [request.out, request.rrd, request.foxglove_layout]
    log = checked_log_input(request.bag, outputs, overwrite=request.overwrite)
    summary = summary or inspect_log(log)
    _check_topic_collisions(summary)
    reader = FrameReader(log, reader_options, summary=summary)
    # one camera: /otas/...; several: /otas/<camera>/...
    topics = camera_topics(prompts, [c.camera for c in reader.cameras])
    lidar = resolve_lidar_topics(log, summary.topics, request.lidar)
    if request.lidar_map is not None:
        map_provenance(request.lidar_map)  # an --lidar-map that is no map is said before models load
    if lidar.topics and prompts is None:
        if request.lidar:
            raise UsageError("`lidar_topics` labels scans with the classes: give `positive` or `classes`")
        lidar = LidarTopics(
            (), (*lidar.warnings, *(f"point cloud {t} not labelled: no prompts" for t in lidar.topics))
        )
    reader.report.warnings.extend(lidar.warnings)
    return AnnotateInput(request, log, summary, reader, topics, lidar)


def annotate(
    request: AnnotateRequest,
    preset: Preset,
    encoders: EncoderSet,
    prompts: PromptSet | None,
    reader_options: ReaderOptions | None = None,
    *,
    on_labels: Callable[[Frame, np.ndarray], None] | None = None,
    on_scan: Callable[[LabelledScan], None] | None = None,
    progress: Progress | None = None,
    opened: AnnotateInput | None = None,
) -> AnnotateReport:
    """Annotate a log: OTAS masks, similarity maps, overlays and tokens as new ``/otas/`` topics.

    The outputs are written under temporary names and renamed when complete.

    Args:
        request: The log and the outputs.
        preset: The preset the models and scores follow.
        encoders: The models (:meth:`ModelSetup.build`).
        prompts: The classes; None: only the ``/otas/tokens`` are written (prompt later with
            ``otas-logs prompt``).
        reader_options: How the frames are read (None: the defaults); those ``opened`` was made
            with, when given.
        on_labels: Sees ``(frame, labels)`` for every labelled frame (``label --format mcap`` writes
            its dataset from it, so the models run once).
        on_scan: Sees every labelled scan.
        progress: Told of every frame written.
        opened: The input already checked by :func:`open_annotate_input` (its reader is used up);
            None: it is checked here.

    Returns:
        What was written, with frame and message counts and the reader's report.

    Raises:
        InputNotFoundError: A part of the log does not exist.
        InputLogError: The log cannot be read, or ``request.lidar_map`` is not an otas-logs map.
        OutputExistsError: An output exists and ``request.overwrite`` is False.
        UsageError: An output would overwrite the log, the log is an annotated output already,
            ``request.lidar`` names no point cloud of the log or scans without prompts, or
            ``request.lidar_map`` has nothing to label (no scans, no prompts, another text encoder's map).
        OutputError: An output cannot be written.
    """
    opened = opened or open_annotate_input(request, prompts, reader_options)
    log, summary, reader, topics = opened.log, opened.summary, opened.reader, opened.topics
    names = [c.camera for c in reader.cameras]
    voxels = _voxel_labels(request, opened.lidar, prompts, encoders)
    extra: dict[str, Any] = {"cameras": cameras_provenance(reader.cameras, topics)}
    if len(names) == 1:  # what logs made before several cameras recorded, read by older consumers
        extra["reader_topics"] = reader.topics.sources.__dict__
    provenance = build_provenance(
        command="annotate",
        preset=preset,
        encoders=encoders,
        prompts=prompts,
        input_path=log,
        input_summary=summary.to_json_dict(),
        extra={
            **extra,
            "passthrough": request.passthrough,
            **lidar_provenance(opened.lidar, request.point_labels, voxels),
        },
    )
    camera_streams = {t for c in reader.cameras for t in (c.rgb, c.camera_info)}
    keep = (lambda _t: True) if request.passthrough else camera_streams.__contains__
    totals = [frames_to_expect(summary, c.rgb, reader_options) for c in reader.cameras]
    total = None if None in totals else sum(t for t in totals if t is not None)
    report = AnnotateReport(
        out=request.out, rrd=request.rrd, read=reader.report, foxglove_layout=request.foxglove_layout
    )
    report.per_camera = dict.fromkeys(names, 0)
    camera_frames: dict[str, str] = {}  # each camera's first frame_id: its layout panel follows it
    batch_size = request.batch_size or preset.runtime.batch_size
    start = time.perf_counter()
    with JobOutputs(provenance, overwrite=request.overwrite, progress=progress) as outputs:
        stream = outputs.open(request.out)
        tmp_layout = None if request.foxglove_layout is None else outputs.temporary(request.foxglove_layout)
        recording = outputs.recording(request.rrd, RerunRecording, prompts=prompts, cameras=names)
        advance = outputs.progress(total, "annotate")
        mcap = Ros2McapWriter(stream)
        writer = AnnotationWriter(
            mcap,
            iter_raw_messages(log),
            topics=topics,
            prompts=prompts,
            language_model=encoders.language.model_id,
            recording=recording,
            keep_topic=keep,
            on_frame=advance,
            scan_topics=opened.lidar.topics,
        )
        outputs.callback(writer.abort)  # on any failure: stop the writer; the temporaries are removed
        world_frame = reader_options.world_frame if reader_options else None

        def submit_scan(labelled: LabelledScan, log_time_ns: int) -> None:
            writer.submit_scan(labelled, log_time_ns)
            if on_scan is not None:
                on_scan(labelled)

        scan_labels = ScanLabelling.start(
            log,
            opened.lidar.topics,
            names,
            request.point_labels,
            submit_scan,
            world_frame=world_frame,
            voxels=voxels,
            pose=pose_source(reader),
        )
        report.scans = scan_labels.report
        pipeline = Otas2D(preset, encoders, prompts, full_similarity=True)
        # several cameras: frames of every camera batched together, one batch per image size;
        # a window of frames is written in read order, so the output stays in log-time order
        for window in windows(reader, batch_size * len(names)):
            for frame, annotation, seg in _annotated(pipeline, window, batch_size):
                writer.submit(frame, annotation, None if seg is None else seg.similarity)
                scan_labels.frame(frame, seg)
                if on_labels is not None and seg is not None:
                    on_labels(frame, seg.labels)
                report.per_camera[frame.camera] = report.per_camera.get(frame.camera, 0) + 1
                camera_frames.setdefault(frame.camera, frame.frame_id)
            report.frames += len(window)
        scan_labels.finish()
        report.model_seconds = sum(pipeline.times.seconds.values())
        report.counts = writer.close()
        if request.passthrough:
            copy_extras(mcap, log)
        for name, record in outputs.metadata().items():
            mcap.add_metadata(name, record)
        mcap.finish()
        if recording is not None:
            recording.close()
        if tmp_layout is not None:
            tmp_layout.write_text(_layout(opened, camera_frames), encoding="utf-8")
    report.seconds = time.perf_counter() - start
    return report


def _layout(opened: AnnotateInput, camera_frames: dict[str, str]) -> str:
    """The Foxglove layout of a run: each camera's panels (the 3D one follows the first camera's
    frame), the labelled scans in 3D."""
    request = opened.request
    layout = [
        LayoutTopics(
            opened.topics[c.camera],
            rgb=c.rgb,
            depth=c.depth if request.passthrough else None,  # else not copied
            camera_info=c.camera_info,
            camera_frame=camera_frames.get(c.camera),
            camera=c.camera,
        )
        for c in opened.reader.cameras
    ]
    return layout_text(layout, [labelled_topic(t) for t in opened.lidar.topics])


def _annotated(
    pipeline: Otas2D, window: list[Frame], batch_size: int
) -> list[tuple[Frame, FrameAnnotation, FrameSegmentation | None]]:
    """The window's frames with their annotations, in the window's order; the models see batches
    of at most ``batch_size`` frames of one image size (of any camera)."""
    out: list[tuple[Frame, FrameAnnotation, FrameSegmentation | None] | None] = [None] * len(window)
    for members in size_groups(window, batch_size):
        batch = [window[i] for i in members]
        result = pipeline.run([f.rgb for f in batch])
        segs: Sequence[FrameSegmentation | None] = result.segmentations or [None] * len(batch)
        for i, frame, alignment, seg in zip(members, batch, result.alignments, segs, strict=True):
            annotation = FrameAnnotation(
                stamp_ns=frame.stamp_ns,
                log_time_ns=frame.rgb_log_time_ns,
                frame_id=frame.frame_id,
                rgb=frame.rgb,
                alignment=alignment,
                labels=None if seg is None else seg.labels,
                similarity=None if seg is None else seg.similarity_full,
                camera=frame.camera,
            )
            out[i] = (frame, annotation, seg)
    return [o for o in out if o is not None]


def _voxel_labels(
    request: AnnotateRequest, lidar: LidarTopics, prompts: PromptSet | None, encoders: EncoderSet
) -> VoxelLabels | None:
    if request.lidar_map is None:
        return None
    if not lidar.topics or prompts is None:
        raise UsageError(
            f"`lidar_map` {request.lidar_map}: the log has no LiDAR scans to label, or no prompts"
        )
    return VoxelLabels.from_map(request.lidar_map, prompts, encoders.text, encoders.language.model_id)


def _check_topic_collisions(summary: LogSummary) -> None:
    existing = [t.topic for t in summary.topics if t.topic.startswith(PREFIX + "/")]
    if existing:
        raise UsageError(
            f"input already has {PREFIX}/ topics ({existing[0]}, ...): it is an annotated output. Annotate "
            "the original log (`camera='all'` annotates every camera into one output); `otas-logs prompt` "
            "changes the prompts of the cameras it has"
        )

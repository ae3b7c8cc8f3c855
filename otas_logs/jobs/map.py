"""``otas-logs map``: a log with depth and poses in; a language-queryable voxel map out.

Keyframes (the reader's gating) are encoded once each, in batches; all of them (or windows of the
preset's ``spatial.window`` keyframes) are clustered jointly and fused into one global voxel grid by
running sums, so with windows memory follows the window and the map, not the log. Outputs: an MCAP
with the map (PointCloud2, the voxel vectors, the trajectory, provenance) and optionally a Rerun
recording; both written under temporary names.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from otas_logs.config.preset import Preset, SpatialConfig
from otas_logs.errors import InputLogError, UsageError
from otas_logs.formats.provenance import build_provenance
from otas_logs.formats.voxel_map import (
    write_map_mcap,
)
from otas_logs.frames.options import ReaderOptions
from otas_logs.frames.reader import FrameReader, camera_batches
from otas_logs.frames.records import Frame, ReadReport
from otas_logs.models.build import EncoderSet
from otas_logs.progress import Progress, frames_to_expect, no_progress
from otas_logs.sinks.job_outputs import JobOutputs
from otas_logs.sinks.map_recording import MapRecording
from otas_logs.sources.inspect import inspect_log
from otas_logs.sources.log_input import LogLike
from otas_logs.stages.prompting import PromptSet
from otas_logs.stages.spatial import OtasSpatial, SpatialTimes
from otas_logs.stages.voxel_scores import VoxelScores, score_voxels
from otas_logs.writers.atomic import checked_log_input

__all__ = ["MapReport", "MapRequest", "build_map"]


@dataclass(frozen=True)
class MapRequest:
    """What :func:`build_map` reads and writes (``otas-logs map``).

    Attributes:
        bag: The log, with depth and poses: a path, or the parts of one split recording.
        out: The map MCAP to write.
        rrd: Also a Rerun recording here; None: none.
        overwrite: Whether existing outputs may be replaced.
    """

    bag: LogLike  # a path, or the parts of one split recording
    out: Path
    rrd: Path | None = None
    overwrite: bool = False


@dataclass
class MapReport:
    out: Path
    rrd: Path | None
    voxels: int = 0
    seconds: float = 0.0
    times: SpatialTimes = field(default_factory=SpatialTimes)
    labelled: dict[str, int] = field(default_factory=dict)
    read: ReadReport | None = None

    def describe(self) -> str:
        t = self.times
        split = ", ".join(f"{k} {v:.1f} s" for k, v in t.seconds.items())
        lines = [
            f"mapped {t.keyframes} keyframes in {t.windows} windows in {self.seconds:.1f} s ({split})",
            f"wrote {self.out}: {self.voxels} voxels"
            + "".join(f", {name} {n}" for name, n in self.labelled.items()),
        ]
        if self.rrd is not None:
            lines.append(f"wrote {self.rrd}")
        if self.read is not None:
            lines.append(f"frames read: {self.read.describe()}")
        return "\n".join(lines)


def build_map(
    request: MapRequest,
    preset: Preset,
    encoders: EncoderSet,
    prompts: PromptSet | None,
    reader_options: ReaderOptions | None = None,
    *,
    progress: Progress | None = None,
    pass_progress: Progress | None = None,
    notify: Callable[[str], None] | None = None,
) -> MapReport:
    """Map a log with depth and poses into a language-queryable voxel map (OTAS Spatial).

    The outputs are written under temporary names and renamed when complete.

    Args:
        request: The log and the outputs.
        preset: The preset the map follows (its ``spatial`` settings, the defaults without them).
        encoders: The models.
        prompts: The classes the voxels are scored on; None: the voxels are not scored.
        reader_options: How the frames are read (cameras, keyframe gating); None: the defaults.
            Depth and poses must stay on.
        progress: Told of the keyframes read.
        pass_progress: Told of the joint passes over them (see :class:`OtasSpatial`).
        notify: Told of the memory plan before the first keyframe is encoded.

    Returns:
        What was written: voxels, voxels per class, the stages' times and the reader's report.

    Raises:
        InputNotFoundError: A part of the log does not exist.
        InputLogError: The log cannot be read, has no depth topic, or gives no keyframe with depth
            and pose or no valid depth to map.
        OutputExistsError: An output exists and ``request.overwrite`` is False.
        UsageError: An output would overwrite the log, or ``reader_options`` switch depth or poses off.
        ResourceError: The keyframes or the map would not fit the device's memory.
        OutputError: An output cannot be written.
    """
    log = checked_log_input(request.bag, [request.out, request.rrd], overwrite=request.overwrite)
    summary = inspect_log(log)
    options = reader_options or ReaderOptions()
    if options.depth_topic == "" or not options.with_pose:
        raise UsageError("a map needs depth and camera poses: do not switch them off")
    reader = FrameReader(log, options, summary=summary)
    _check_depth_cameras(log, reader)
    spatial = preset.spatial or SpatialConfig()
    provenance = build_provenance(
        command="map",
        preset=preset,
        encoders=encoders,
        prompts=prompts,
        input_path=log,
        input_summary=summary.to_json_dict(),
        extra={
            "reader_topics": reader.topics.sources.__dict__,
            "cameras": [{"camera": c.camera, **c.sources.__dict__} for c in reader.cameras],
            "window": spatial.window,
        },
    )
    report = MapReport(out=request.out, rrd=request.rrd, read=reader.report)
    start = time.perf_counter()
    with JobOutputs(provenance, overwrite=request.overwrite, progress=progress) as outputs:
        tmp_mcap = outputs.temporary(request.out)
        recording = outputs.recording(
            request.rrd, MapRecording, cameras=[c.camera for c in reader.cameras if c.depth]
        )  # the cameras that give keyframes
        counts = [frames_to_expect(summary, c.rgb, options) for c in reader.cameras if c.depth]
        expected = None if None in counts else sum(c for c in counts if c is not None)
        pipeline = OtasSpatial(
            preset,
            encoders,
            expected_keyframes=None if _gated(options) else expected,
            spill_dir=request.out.parent,  # beside the output: the command's own folder
            progress=pass_progress,
            notify=notify,
        )
        outputs.callback(pipeline.close)  # spilled keyframes go on every exit
        poses: list[tuple[int, np.ndarray]] = []  # the path of the first camera with depth
        path_camera = next(c.camera for c in reader.cameras if c.depth)
        keyframes_read = 0
        with_depth = 0  # keyframes with any valid depth pixel, for the error when nothing is mapped
        last: Frame | None = None
        # frames the reader could not complete (no depth or pose) are in its report
        keyframes = (f for f in reader if f.depth_m is not None and f.world_from_camera is not None)
        # several cameras: their keyframes share batches, one image size each
        with (progress or no_progress)(expected, "map") as advance:  # closed before the joint passes
            for batch in camera_batches(keyframes, preset.runtime.batch_size, len(reader.cameras)):
                pipeline.add(batch)
                for frame in batch:
                    assert frame.world_from_camera is not None  # keyframes have one
                    keyframes_read += 1
                    if frame.camera == path_camera:
                        poses.append((frame.stamp_ns, frame.world_from_camera))
                    with_depth += frame.valid_depth_fraction > 0
                    if recording is not None:
                        recording.log_keyframe(frame)
                    advance()
                last = batch[-1]
        if last is None:
            raise InputLogError(f"{log}: no keyframe with depth and pose was read")
        voxels = pipeline.finish()
        if len(voxels) == 0:  # an empty map is no map: all depth NaN, zero or beyond the range
            raise _nothing_mapped(log, reader, with_depth, keyframes_read, spatial)
        scores = score_voxels(voxels.features, prompts, encoders.text) if prompts is not None else None
        world = last.world_frame or "world"
        outputs.add_provenance(
            map={
                "voxels": len(voxels),
                "keyframes": keyframes_read,
                "voxel_size_m": spatial.voxel_size_m,
                "voxel_origin_m": list(voxels.origin_m),
                "window": spatial.window,
            }
        )
        with open(tmp_mcap, "wb") as stream:
            write_map_mcap(
                stream,
                voxels,
                scores,
                poses=poses,
                metadata=outputs.metadata(),
                language_model=encoders.language.model_id,
                stamp_ns=last.stamp_ns,
                log_time_ns=last.rgb_log_time_ns,
                world_frame=world,
            )
        if recording is not None:
            colors = [c.color for c in prompts.classes] if prompts is not None else []
            recording.log_map(voxels, scores, colors, np.array([p[:3, 3] for _, p in poses]))
            recording.close()
    report.seconds = time.perf_counter() - start
    report.times, report.voxels = pipeline.times, len(voxels)
    report.labelled = _labelled(scores)
    return report


def _check_depth_cameras(log: object, reader: FrameReader) -> None:
    """Refuse a log without depth; a colour-only camera of several is left out with a warning."""
    without = [c for c in reader.cameras if c.depth is None]
    if len(without) == len(reader.cameras):
        raise InputLogError(f"{log}: no depth topic found; a map needs depth (name it with `depth_topic`)")
    if without:  # --camera all: a colour-only camera has nothing to put in the map
        reader.report.warnings.extend(
            f"camera {c.camera} ({c.rgb}) has no depth: not mapped" for c in without
        )


def _gated(options: ReaderOptions) -> bool:
    """Keyframe gating: how many keyframes come is not known in advance."""
    return options.min_translation_m > 0 or options.min_rotation_deg > 0


def _nothing_mapped(
    log: object, reader: FrameReader, with_depth: int, keyframes: int, spatial: SpatialConfig
) -> InputLogError:
    return InputLogError(
        f"{log}: no valid depth to map: {with_depth} of {keyframes} keyframes on "
        f"{reader.topics.depth!r} have any valid depth pixel, and no cell has a depth within "
        f"spatial.max_depth_m = {spatial.max_depth_m:g} m"
    )


def _labelled(scores: VoxelScores | None) -> dict[str, int]:
    if scores is None:
        return {}
    labels = scores.labels.cpu().numpy()
    return {name: int((labels == i + 1).sum()) for i, name in enumerate(scores.class_names)}

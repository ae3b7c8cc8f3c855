"""``otas-logs query``: new prompts on a saved voxel map, with the text encoder alone.

The map MCAP's ``/otas/map/voxels`` holds every voxel's language vector; the prompts are scored on
them with the rule ``map`` uses, so the similarities equal those of mapping with the prompt. The
outputs (any of: an MCAP with the new cloud and the map's voxels and trajectory copied, a Rerun
recording, a PLY) are written under temporary names.
"""

from __future__ import annotations

import contextlib
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from otas_logs.config.preset import Preset
from otas_logs.errors import InputLogError, InputNotFoundError, shown
from otas_logs.jobs.provenance import PROVENANCE_RECORD, metadata_record, read_provenance, run_provenance
from otas_logs.models.protocols import TextEncoder
from otas_logs.ros.typestore import decode_stored
from otas_logs.sinks.atomic import atomic_output, check_job_outputs
from otas_logs.sinks.map_recording import MapRecording
from otas_logs.sinks.voxel_map import (
    TRAJECTORY_TOPIC,
    VOXELS_TOPIC,
    VOXELS_TYPE,
    cloud_array,
    voxel_map_from_msg,
    write_map_mcap,
    write_ply,
)
from otas_logs.sources.mcap_chunks import require_summary
from otas_logs.stages.prompting import PromptSet
from otas_logs.stages.voxel_scores import VoxelScores, score_voxels
from otas_logs.stages.voxels import VoxelMap

__all__ = ["QueryReport", "QueryRequest", "StoredMap", "map_provenance", "query_map", "read_map"]


@dataclass(frozen=True)
class QueryRequest:
    map_path: Path
    out: Path | None = None
    rrd: Path | None = None
    ply: Path | None = None
    overwrite: bool = False


@dataclass(frozen=True)
class StoredMap:
    voxels: VoxelMap
    language_model: str
    world_frame: str
    stamp_ns: int
    log_time_ns: int
    poses: list[tuple[int, np.ndarray]]
    provenance: dict


@dataclass
class QueryReport:
    voxels: int = 0
    seconds: float = 0.0
    labelled: dict[str, int] = field(default_factory=dict)
    written: list[Path] = field(default_factory=list)

    def describe(self) -> str:
        counts = ", ".join(f"{name} {n}" for name, n in self.labelled.items())
        lines = [f"scored {self.voxels} voxels in {self.seconds:.2f} s: {counts}"]
        lines += [f"wrote {path}" for path in self.written]
        return "\n".join(lines)


def map_provenance(path: Path) -> dict:
    """The provenance of a ``map`` output; one-line errors for anything else."""
    if not path.exists():
        raise InputNotFoundError(f"{path}: map not found")
    if VOXELS_TOPIC not in {c.topic for c in require_summary(path).channels.values()}:
        raise InputLogError(
            f"{path}: no {VOXELS_TOPIC} topic: not an otas-logs map (make one with `otas-logs map`)"
        )
    return read_provenance(path)


def read_map(path: Path) -> StoredMap:
    """The voxel map and trajectory of a ``map`` output."""
    from otas_logs.sources.mcap_checks import mcap_errors  # noqa: PLC0415
    from otas_logs.sources.mcap_messages import open_mcap  # noqa: PLC0415

    if not path.exists():
        raise InputNotFoundError(f"{path}: map not found")
    if VOXELS_TOPIC not in {c.topic for c in require_summary(path).channels.values()}:
        raise InputLogError(
            f"{path}: no {VOXELS_TOPIC} topic: not an otas-logs map (make one with `otas-logs map`)"
        )
    provenance = read_provenance(path)
    found: dict[str, Any] = {}
    with open(path, "rb") as stream:
        opened = open_mcap(path, stream)  # checks the records before mcap trusts what they declare
        with mcap_errors(path):
            for _, channel, message in opened.reader.iter_messages(topics=[VOXELS_TOPIC, TRAJECTORY_TOPIC]):
                found[channel.topic] = (message, bytes(message.data))
    if VOXELS_TOPIC not in found:
        raise InputLogError(f"{path}: no {VOXELS_TOPIC} message (not an otas-logs map)")
    message, data = found[VOXELS_TOPIC]
    msg: Any = decode_stored(data, VOXELS_TYPE, f"{path}: {VOXELS_TOPIC}")
    poses = []
    if TRAJECTORY_TOPIC in found:
        path_msg: Any = decode_stored(
            found[TRAJECTORY_TOPIC][1], "nav_msgs/msg/Path", f"{path}: {TRAJECTORY_TOPIC}"
        )
        with np.errstate(invalid="ignore", divide="ignore"):  # a zero rotation: NaN, refused below
            poses = [(_stamp(p.header), _pose_matrix(p.pose)) for p in path_msg.poses]
        if not all(np.isfinite(m).all() for _, m in poses):
            raise InputLogError(f"{path}: {TRAJECTORY_TOPIC}: poses that are not finite (or zero rotations)")
    return StoredMap(
        voxels=voxel_map_from_msg(msg, path, _origin(provenance, path)),
        language_model=msg.language_model,
        world_frame=msg.header.frame_id,
        stamp_ns=_stamp(msg.header),
        log_time_ns=message.log_time,
        poses=poses,
        provenance=provenance,
    )


def query_map(
    request: QueryRequest, preset: Preset, text: TextEncoder, prompts: PromptSet, *, weights: str
) -> QueryReport:
    outputs = [p for p in (request.out, request.rrd, request.ply) if p is not None]
    check_job_outputs(request.map_path, outputs, overwrite=request.overwrite, what="map")
    start = time.perf_counter()
    stored = read_map(request.map_path)
    model, dim = text.model_id, text.embed_dim
    if (stored.language_model, stored.voxels.features.shape[1]) != (model, dim):
        raise InputLogError(
            f"{request.map_path}: the map holds {stored.voxels.features.shape[1]}-d vectors of "
            f"{stored.language_model!r}; the text encoder is {model!r} ({dim}-d): use the encoder that mapped"
        )
    scores = score_voxels(stored.voxels.features, prompts, text)
    random = weights == "random"
    provenance = {
        **run_provenance(command="query", preset=preset, prompts=prompts, random_weights=random),
        "language_model": model,
        "weights": weights,
        "random_weights": random or bool(stored.provenance.get("random_weights")),
        "input_file": request.map_path.name,
        "source_provenance": stored.provenance,
    }
    report = QueryReport(voxels=len(stored.voxels), labelled=_labelled(scores))
    with contextlib.ExitStack() as stack:
        if request.out is not None:
            tmp = stack.enter_context(atomic_output(request.out, overwrite=request.overwrite))
            with open(tmp, "wb") as stream:
                write_map_mcap(
                    stream,
                    stored.voxels,
                    scores,
                    poses=stored.poses,
                    metadata={PROVENANCE_RECORD: metadata_record(provenance)},
                    language_model=stored.language_model,
                    stamp_ns=stored.stamp_ns,
                    log_time_ns=stored.log_time_ns,
                    world_frame=stored.world_frame,
                )
        if request.rrd is not None:
            tmp = stack.enter_context(atomic_output(request.rrd, overwrite=request.overwrite))
            recording = MapRecording(
                tmp, recording_id=str(uuid.uuid4()), provenance=provenance, keyframes=False
            )
            trajectory = np.array([p[:3, 3] for _, p in stored.poses]).reshape(-1, 3)
            recording.log_map(stored.voxels, scores, [c.color for c in prompts.classes], trajectory)
            recording.close()
        if request.ply is not None:
            tmp = stack.enter_context(atomic_output(request.ply, overwrite=request.overwrite))
            with open(tmp, "wb") as stream:
                write_ply(stream, cloud_array(stored.voxels, scores))
    report.written = outputs
    report.seconds = time.perf_counter() - start
    return report


def _origin(provenance: dict, path: Path) -> tuple[float, float, float]:
    """The grid origin a map's provenance records (older maps: the world origin)."""
    record = provenance.get("map")
    stored = record.get("voxel_origin_m") if isinstance(record, dict) else None
    if stored is None:
        return (0.0, 0.0, 0.0)
    numbers = isinstance(stored, list) and len(stored) == 3
    if not numbers or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in stored):
        raise InputLogError(
            f"{path}: provenance map.voxel_origin_m must be three numbers, got {shown(stored)}"
        )
    return (float(stored[0]), float(stored[1]), float(stored[2]))


def _labelled(scores: VoxelScores) -> dict[str, int]:
    labels = scores.labels.cpu().numpy()
    return {name: int((labels == i + 1).sum()) for i, name in enumerate(scores.class_names)}


def _stamp(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _pose_matrix(pose: Any) -> np.ndarray:
    from otas_logs.geometry.transforms import RigidTransform  # noqa: PLC0415

    p, q = pose.position, pose.orientation
    return RigidTransform((p.x, p.y, p.z), (q.x, q.y, q.z, q.w)).matrix()

"""``otas-logs query``: new prompts on a saved voxel map, with the text encoder alone.

The map MCAP's ``/otas/map/voxels`` holds every voxel's language vector; the prompts are scored on
them with the rule ``map`` uses, so the similarities equal those of mapping with the prompt. The
outputs (any of: an MCAP with the new cloud and the map's voxels and trajectory copied, a Rerun
recording, a PLY) are written under temporary names.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from otas_logs.config.preset import Preset
from otas_logs.errors import InputLogError
from otas_logs.formats.provenance import Provenance, run_provenance
from otas_logs.formats.stored_map import read_map
from otas_logs.formats.voxel_map import (
    cloud_array,
    write_map_mcap,
    write_ply,
)
from otas_logs.models.protocols import TextEncoder
from otas_logs.models.weights import WeightsSource
from otas_logs.sinks.job_outputs import JobOutputs
from otas_logs.sinks.map_recording import MapRecording
from otas_logs.stages.prompting import PromptSet
from otas_logs.stages.voxel_scores import VoxelScores, score_voxels
from otas_logs.writers.atomic import check_job_outputs

__all__ = ["QueryReport", "QueryRequest", "query_map"]


@dataclass(frozen=True)
class QueryRequest:
    """What :func:`query_map` reads and writes (``otas-logs query``).

    Attributes:
        map_path: The map MCAP, an ``otas-logs map`` output.
        out: Also an MCAP with the scored cloud and the map's voxels and trajectory here; None: none.
        rrd: Also a Rerun recording of the scored map here; None: none.
        ply: Also the scored voxels as a PLY point cloud here; None: none.
        overwrite: Whether existing outputs may be replaced.
    """

    map_path: Path
    out: Path | None = None
    rrd: Path | None = None
    ply: Path | None = None
    overwrite: bool = False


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


def query_map(
    request: QueryRequest, preset: Preset, text: TextEncoder, prompts: PromptSet, *, weights: WeightsSource
) -> QueryReport:
    """New prompts on a stored voxel map, with ``text`` alone.

    Args:
        request: The map and the outputs (any of an MCAP, a recording, a PLY).
        preset: The preset the scores follow.
        text: The text encoder; it must be the one that mapped.
        prompts: The classes to score.
        weights: Where ``text`` took its weights from (recorded; random says so).

    Returns:
        Voxels scored, per class, and what was written.

    Raises:
        InputNotFoundError: The map does not exist.
        InputLogError: It is not a map of this text encoder, or is damaged.
        OutputExistsError: An output exists and ``request.overwrite`` is False.
    """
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
    random = weights.is_random
    provenance = Provenance(
        {
            **run_provenance(command="query", preset=preset, prompts=prompts, random_weights=random),
            "language_model": model,
            "weights": weights.describe(),
            "random_weights": random or stored.provenance.random_weights,
            "input_file": request.map_path.name,
            "source_provenance": stored.provenance.as_dict(),
        }
    )
    report = QueryReport(voxels=len(stored.voxels), labelled=_labelled(scores))
    with JobOutputs(provenance, overwrite=request.overwrite) as files:
        if request.out is not None:
            write_map_mcap(
                files.open(request.out),
                stored.voxels,
                scores,
                poses=stored.poses,
                metadata=files.metadata(),
                language_model=stored.language_model,
                stamp_ns=stored.stamp_ns,
                log_time_ns=stored.log_time_ns,
                world_frame=stored.world_frame,
            )
        recording = files.recording(request.rrd, MapRecording, keyframes=False)
        if recording is not None:
            trajectory = np.array([p[:3, 3] for _, p in stored.poses]).reshape(-1, 3)
            recording.log_map(stored.voxels, scores, [c.color for c in prompts.classes], trajectory)
            recording.close()
        if request.ply is not None:
            write_ply(files.open(request.ply), cloud_array(stored.voxels, scores))
    report.written = outputs
    report.seconds = time.perf_counter() - start
    return report


def _labelled(scores: VoxelScores) -> dict[str, int]:
    labels = scores.labels.cpu().numpy()
    return {name: int((labels == i + 1).sum()) for i, name in enumerate(scores.class_names)}

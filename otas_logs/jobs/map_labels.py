"""Map-consistent LiDAR labels: an OTAS Spatial map of the log scored with the run's classes, and
each scan point given the label of the voxel it falls in (``--lidar-map``)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from otas_logs.errors import InputLogError, UsageError
from otas_logs.formats.stored_map import read_map
from otas_logs.frames.scans import Scan
from otas_logs.models.protocols import TextEncoder
from otas_logs.stages.point_labels import PointLabels
from otas_logs.stages.prompting import PromptSet
from otas_logs.stages.voxel_scores import score_voxels
from otas_logs.stages.voxels import pack_voxel_keys

__all__ = ["VoxelLabels"]


@dataclass(frozen=True)
class VoxelLabels:
    """An OTAS Spatial map of the log scored with the run's classes: a point takes the label of
    the voxel it falls in (map-consistent labels: one voxel, one label, whenever it is scanned);
    points in no voxel of the map are unlabelled."""

    source: str  # the map file
    world_frame: str
    voxel_size_m: float
    origin_m: tuple[float, float, float]
    keys: np.ndarray  # (V,) int64, sorted
    labels: np.ndarray  # (V,) uint8: 0 none, i + 1 class i
    scores: np.ndarray  # (V,) float32: the best class's normalised similarity

    @classmethod
    def from_map(cls, path: Path, prompts: PromptSet, text: TextEncoder, language_model: str) -> VoxelLabels:

        stored = read_map(path)
        if stored.language_model != language_model:
            raise UsageError(
                f"{path}: the map's voxels are {stored.language_model} vectors, this run's text encoder is "
                f"{language_model}: map the log with this run's preset"
            )
        voxels = stored.voxels
        scores = score_voxels(voxels.features, prompts, text)
        best = scores.similarity.max(dim=0).values if len(voxels) else scores.similarity.sum(dim=0)
        return cls(
            str(path),
            stored.world_frame,
            voxels.voxel_size_m,
            voxels.origin_m,
            voxels.keys.cpu().numpy(),
            scores.labels.cpu().numpy().astype(np.uint8),
            best.cpu().numpy().astype(np.float32),
        )

    def label(self, scan: Scan) -> PointLabels:
        import torch  # noqa: PLC0415

        if scan.world_frame.lstrip("/") != self.world_frame.lstrip("/"):
            raise InputLogError(
                f"{self.source}: the map is in {self.world_frame!r}, the scans of {scan.topic} in "
                f"{scan.world_frame!r}: map the same log in the same world frame (`world_frame`)"
            )
        points = torch.from_numpy(scan.points_world_m)
        keys = pack_voxel_keys(points, self.voxel_size_m, self.origin_m).numpy()
        at = np.minimum(np.searchsorted(self.keys, keys), max(len(self.keys) - 1, 0))
        found = self.keys[at] == keys if len(self.keys) else np.zeros(len(keys), dtype=bool)
        label = np.where(found, self.labels[at] if len(self.keys) else 0, 0).astype(np.uint16)
        score = np.where(found, self.scores[at] if len(self.keys) else 0.0, np.nan).astype(np.float32)
        return PointLabels(label, score, np.where(found, 0, -1).astype(np.int16))

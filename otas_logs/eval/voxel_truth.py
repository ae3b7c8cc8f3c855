"""Ground-truth voxel labels for 3D evaluation: each keyframe's ground-truth classes projected with
the map's own cell geometry, a majority vote per voxel.

Every cell takes the majority class of its pixels and lands at its cell point (median valid
depth, back-projected, in the world), exactly where the map puts that cell's language vector; a
voxel's ground truth is the class most of its cells voted for. The votes are counted once the map
is done, in its grid (its voxel size and origin).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from otas_logs.config.label_ids import IGNORE_ID
from otas_logs.config.preset import CellDepth
from otas_logs.frames.records import Frame
from otas_logs.stages.cells import cell_geometry, cell_index
from otas_logs.stages.voxels import VoxelMap, pack_voxel_keys

__all__ = ["VoxelVotes"]


class VoxelVotes:
    def __init__(self, classes: int, d: int, max_depth_m: float, rule: CellDepth = "median") -> None:
        self.classes, self.d, self.max_depth_m, self.rule = classes, d, max_depth_m, rule
        self._points: list[torch.Tensor] = []  # (M, 3) world points of voting cells, per keyframe
        self._classes: list[np.ndarray] = []  # (M,) their classes

    def add(self, frames: Sequence[Frame], truths: Sequence[np.ndarray]) -> None:
        """Keyframes (with depth and pose) and their (H, W) ground-truth class indices (255 ignore)."""
        for frame, truth in zip(frames, truths, strict=True):
            assert frame.depth_m is not None and frame.world_from_camera is not None, "keyframes carry both"
            geometry = cell_geometry(
                torch.from_numpy(frame.depth_m[None]),
                torch.from_numpy(frame.rgb[None]),
                torch.from_numpy(frame.intrinsics.k[None]),
                torch.from_numpy(frame.world_from_camera[None]),
                self.d,
                max_depth_m=self.max_depth_m,
                rule=self.rule,  # the ground truth's cells are the map's
            )
            height, width = truth.shape
            index = cell_index(height, width, self.d).numpy().reshape(-1)
            counts = np.zeros((self.d * self.d, 256), np.int64)
            np.add.at(counts, (index, truth.reshape(-1)), 1)
            counts[:, IGNORE_ID] = 0  # ignored pixels do not vote
            cell_class = counts[:, : self.classes].argmax(1)
            valid = geometry.valid[0].numpy() & (counts[:, : self.classes].sum(1) > 0)
            self._points.append(geometry.points_world_m[0][torch.from_numpy(valid)])
            self._classes.append(cell_class[valid])

    def labels_for(self, voxels: VoxelMap) -> np.ndarray:
        """(V,) ground-truth class per voxel of the map; 255 for voxels no ground truth reached."""
        votes: dict[int, np.ndarray] = {}
        if self._points:
            keys = pack_voxel_keys(torch.cat(self._points), voxels.voxel_size_m, voxels.origin_m)
            for key, c in zip(keys.tolist(), np.concatenate(self._classes).tolist(), strict=True):
                votes.setdefault(key, np.zeros(self.classes, np.int64))[c] += 1
        out = np.full(len(voxels), IGNORE_ID, dtype=np.uint8)
        for i, key in enumerate(voxels.keys.tolist()):
            found = votes.get(key)
            if found is not None:
                out[i] = int(found.argmax())
        return out

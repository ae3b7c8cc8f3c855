"""Ground-truth voxel labels for 3D evaluation: each keyframe's ground-truth classes projected with
the map's own cell geometry, a majority vote per voxel.

Every cell takes the majority class of its pixels and lands at its cell point (median valid
depth, back-projected, in the world), exactly where the map puts that cell's language vector; a
voxel's ground truth is the class most of its cells voted for.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from otas_logs.frames.records import Frame
from otas_logs.stages.cells import cell_geometry, cell_index
from otas_logs.stages.voxels import pack_voxel_keys

__all__ = ["VoxelVotes"]


class VoxelVotes:
    def __init__(self, classes: int, d: int, voxel_size_m: float, max_depth_m: float) -> None:
        self.classes, self.d, self.voxel_size_m, self.max_depth_m = classes, d, voxel_size_m, max_depth_m
        self.votes: dict[int, np.ndarray] = {}

    def add(self, frames: Sequence[Frame], truths: Sequence[np.ndarray]) -> None:
        """Keyframes (with depth and pose) and their (H, W) ground-truth class indices (255 ignore)."""
        for frame, truth in zip(frames, truths, strict=True):
            geometry = cell_geometry(
                torch.from_numpy(frame.depth_m[None]),
                torch.from_numpy(frame.rgb[None]),
                torch.from_numpy(frame.intrinsics.k[None]),
                torch.from_numpy(frame.world_from_camera[None]),
                self.d,
                max_depth_m=self.max_depth_m,
            )
            index = cell_index(*truth.shape, self.d).numpy().reshape(-1)
            counts = np.zeros((self.d * self.d, 256), np.int64)
            np.add.at(counts, (index, truth.reshape(-1)), 1)
            counts[:, 255] = 0  # ignored pixels do not vote
            cell_class = counts[:, : self.classes].argmax(1)
            valid = geometry.valid[0].numpy() & (counts[:, : self.classes].sum(1) > 0)
            keys = pack_voxel_keys(geometry.points_world_m[0][torch.from_numpy(valid)], self.voxel_size_m)
            for key, c in zip(keys.tolist(), cell_class[valid].tolist(), strict=True):
                self.votes.setdefault(key, np.zeros(self.classes, np.int64))[c] += 1

    def labels_for(self, keys: torch.Tensor) -> np.ndarray:
        """(V,) ground-truth class per map voxel; 255 for voxels no ground truth reached."""
        out = np.full(keys.numel(), 255, dtype=np.uint8)
        for i, key in enumerate(keys.tolist()):
            votes = self.votes.get(key)
            if votes is not None:
                out[i] = int(votes.argmax())
        return out

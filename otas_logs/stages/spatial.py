"""OTAS Spatial: keyframes -> a language-queryable voxel map, window by window.

Each keyframe is encoded once (DINO and CLIP at their native grids, kept until its window is
done). A window of keyframes (all of them by default, as the reference clusters) is clustered
jointly, over the cells with valid depth of all its frames, so cluster identities are shared
across views; CLIP vectors are pooled per (frame, cluster) and every cell's world point carries
its pooled vector into the global voxel grid.

The positional prior: ``position_weight`` times either the unit vector of the world point
(``direction``, the reference's default, weight 1) or the world point centred on the window and
divided by its RMS spread (``xyz``, scale-free) is appended to each visual token and the
concatenation is L2-normalised before PCA (the reference's ``[token, p / |p|]``). At weight 0 the
tokens go to PCA as they are.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections import defaultdict
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F

from otas_logs.config.preset import Preset, SpatialConfig
from otas_logs.errors import ShapeError, UsageError
from otas_logs.frames.records import Frame
from otas_logs.models.build import EncoderSet
from otas_logs.models.preprocess import for_encoder, to_uint8_batch
from otas_logs.stages.alignment import clip_to_grid, to_grid
from otas_logs.stages.cells import CellGeometry, cell_geometry
from otas_logs.stages.kmeans import cluster
from otas_logs.stages.reduce import pca_reduce
from otas_logs.stages.voxels import VoxelGrid, VoxelMap
from otas_logs.stages.window_memory import WindowMemory

__all__ = [
    "OtasSpatial",
    "SpatialTimes",
    "cluster_window",
    "pool_window",
    "position_features",
    "spatial_tokens",
]


@dataclass
class SpatialTimes:
    seconds: dict[str, float] = field(default_factory=lambda: defaultdict(float))
    keyframes: int = 0
    windows: int = 0


def spatial_tokens(visual: torch.Tensor, points_m: torch.Tensor, config: SpatialConfig) -> torch.Tensor:
    """(M, C) visual tokens and their (M, 3) world points -> the rows PCA sees: the tokens alone at
    weight 0, else the L2-normalised concatenation with the positional term."""
    if config.position_weight == 0:
        return visual
    return F.normalize(torch.cat([visual, position_features(points_m, config)], dim=-1), dim=-1)


def position_features(points_m: torch.Tensor, config: SpatialConfig) -> torch.Tensor:
    """(M, 3) world points -> (M, 3) positional term, scaled by ``position_weight``."""
    if config.position_mode == "direction":
        return config.position_weight * F.normalize(points_m, dim=-1)
    if config.position_mode == "xyz":
        centred = points_m - points_m.mean(0, keepdim=True)
        spread = centred.pow(2).sum(-1).mean().sqrt().clamp_min(1e-6)
        return config.position_weight * centred / spread
    raise UsageError(f"spatial.position_mode must be 'direction' or 'xyz', got {config.position_mode!r}")


def cluster_window(
    visual: torch.Tensor, geometry: CellGeometry, preset: Preset
) -> tuple[torch.Tensor, torch.Tensor]:
    """Joint PCA and k-means over the valid cells of a window's (N, d*d, C) L2-normalised visual
    tokens -> (frame index, cluster id) per valid cell, both (M,) int64 (M = 0: too few cells)."""
    if visual.ndim != 3 or geometry.valid.shape != visual.shape[:2]:
        raise ShapeError("visual / valid", "(N, d*d, C) and (N, d*d)", (*visual.shape, *geometry.valid.shape))
    spatial, alignment = preset.spatial or SpatialConfig(), preset.alignment
    valid = geometry.valid
    frames = torch.arange(visual.shape[0], device=visual.device)[:, None].expand(visual.shape[:2])[valid]
    if frames.numel() < alignment.clusters:
        return frames[:0], frames[:0]
    tokens = spatial_tokens(visual[valid].float(), geometry.points_world_m[valid], spatial)
    reduced = pca_reduce(tokens[None], min(alignment.pca_components, tokens.shape[-1]))
    return frames, cluster(reduced, alignment)[0]


def pool_window(
    language: torch.Tensor, valid: torch.Tensor, frames: torch.Tensor, labels: torch.Tensor, k: int
) -> torch.Tensor:
    """Masked average pooling per (frame, cluster) of the (N, d*d, E) dense CLIP vectors; every
    valid cell gets its group's L2-normalised vector -> (M, E)."""
    groups = frames * k + labels
    size = language.shape[0] * k
    sums = torch.zeros(size, language.shape[-1], dtype=torch.float32, device=language.device)
    sums.index_add_(0, groups, language[valid].float())
    counts = torch.bincount(groups, minlength=size).clamp_min(1)
    return F.normalize(sums / counts[:, None], dim=-1)[groups]


class OtasSpatial:
    """Feed keyframes with :meth:`add`; :meth:`finish` closes the last window and returns the map.

    ``spatial.window`` keyframes are clustered together (0: all of them). Before each batch is
    encoded, the memory the open window will need when it closes is checked against what the
    device has free (with ``expected_keyframes``, the whole log's count, at the first batch).
    """

    def __init__(
        self, preset: Preset, encoders: EncoderSet, *, expected_keyframes: int | None = None
    ) -> None:
        self.preset, self.encoders = preset, encoders
        self.spatial = preset.spatial or SpatialConfig()
        self.window = self.spatial.window
        self.expected_keyframes = expected_keyframes
        self.device = encoders.runtime.device
        self.grid = VoxelGrid(
            self.spatial.voxel_size_m,
            encoders.language.embed_dim,
            self.device,
            origin=self.spatial.voxel_origin,
        )
        self.times = SpatialTimes()
        # per keyframe of the open window: native encoder grids and cell geometry, not the pixels
        self._pending: list[tuple[torch.Tensor, torch.Tensor, CellGeometry]] = []
        self._size: tuple[int, int] | None = None

    @contextlib.contextmanager
    def _timed(self, stage: str) -> Iterator[None]:
        start = time.perf_counter()
        yield
        self.encoders.runtime.synchronize()
        self.times.seconds[stage] += time.perf_counter() - start

    def add(self, frames: Sequence[Frame]) -> None:
        """Keyframes with depth and pose (the caller checks); encoded now, in one batch."""
        if not frames:
            return
        for f in frames:
            if f.depth_m is None or f.world_from_camera is None:
                raise UsageError(f"frame {f.index}: the map needs depth and a camera pose")
        sizes = {f.rgb.shape[:2] for f in frames}
        if self._pending and self._size is not None:
            sizes.add(self._size)
        if len(sizes) != 1:
            raise UsageError(f"keyframes of several sizes {sorted(sizes)} in one window; map one camera")
        self._check_memory(len(frames), *frames[0].rgb.shape[:2])
        self._size = frames[0].rgb.shape[:2]
        with self._timed("encoders"):
            images = to_uint8_batch([f.rgb for f in frames], self.device)
            vision = self.encoders.vision.encode(for_encoder(images, self.encoders.vision))
            language = self.encoders.language.encode_dense(for_encoder(images, self.encoders.language))
        with self._timed("geometry"):
            geometry = self._geometry(frames, self.preset.alignment.grid_size)
        for i in range(len(frames)):
            cells = CellGeometry(geometry.points_world_m[i], geometry.valid[i], geometry.colors_rgb[i])
            self._pending.append((vision[i], language[i], cells))
            self.times.keyframes += 1
            if len(self._pending) == self.window:
                self._close_window()

    def finish(self) -> VoxelMap:
        self._close_window()
        return self.grid.finish(self.spatial.voxel_position)

    def _check_memory(self, adding: int, height: int, width: int) -> None:
        vision, language = self.encoders.vision, self.encoders.language
        memory = WindowMemory.estimate(
            self.preset,
            math.prod(vision.grid_size(height, width)),
            vision.feature_dim,
            math.prod(language.grid_size(height, width)),
            language.embed_dim,
        )
        pending = len(self._pending)
        total = pending + adding
        if self.expected_keyframes is not None and self.times.keyframes == 0:
            total = max(total, self.expected_keyframes)  # the first batch: refuse before any work
        memory.check(min(total, self.window) if self.window else total, pending, self.device)

    def _close_window(self) -> None:
        if not self._pending:
            return
        pending, self._pending = self._pending, []
        d, n = self.preset.alignment.grid_size, len(pending)
        geometry = CellGeometry(
            torch.stack([g.points_world_m for *_, g in pending]),
            torch.stack([g.valid for *_, g in pending]),
            torch.stack([g.colors_rgb for *_, g in pending]),
        )
        with self._timed("clustering"):
            vision = torch.stack([v for v, _, _ in pending]).float()
            visual = to_grid(F.normalize(vision, dim=-1), d, "bilinear").reshape(n, d * d, -1)
            cell_frames, labels = cluster_window(visual, geometry, self.preset)
        valid = geometry.valid if cell_frames.numel() else torch.zeros_like(geometry.valid)
        with self._timed("pooling"):
            language = torch.stack([lang for _, lang, _ in pending]).float()
            language = clip_to_grid(language, d, self.preset.alignment.clip_lookup).reshape(n, d * d, -1)
            features = pool_window(language, valid, cell_frames, labels, self.preset.alignment.clusters)
        with self._timed("voxelisation"):
            self.grid.add(geometry.points_world_m[valid], features, geometry.colors_rgb[valid])
        self.times.windows += 1

    def _geometry(self, frames: Sequence[Frame], d: int) -> CellGeometry:
        depths, world_from_cameras = [], []
        for f in frames:
            assert f.depth_m is not None and f.world_from_camera is not None  # checked when added
            depths.append(f.depth_m)
            world_from_cameras.append(f.world_from_camera)
        depth = torch.from_numpy(np.stack(depths)).to(self.device)
        rgb = torch.from_numpy(np.stack([f.rgb for f in frames])).to(self.device)
        k = torch.from_numpy(np.stack([f.intrinsics.k for f in frames])).to(self.device)
        poses = torch.from_numpy(np.stack(world_from_cameras)).to(self.device)
        return cell_geometry(depth, rgb, k, poses, d, max_depth_m=self.spatial.max_depth_m)

"""OTAS Spatial: keyframes -> a language-queryable voxel map, window by window.

Each keyframe is encoded once (DINO and CLIP at their native grids, kept until its window is
done: in memory, or spilled to disk past a budget). A window of keyframes (all of them by default,
as the reference clusters) is clustered jointly, over the cells with valid depth of all its frames,
so cluster identities are shared across views; CLIP vectors are pooled per (frame, cluster) and
every cell's world point carries its pooled vector into the global voxel grid.

:func:`cluster_window` and :func:`pool_window` are the joint clustering in memory, over a window's
stacked d x d copies (the definition); :class:`OtasSpatial` computes the same in passes over the
stored keyframes (``stages.joint``), so memory follows the reduced rows, not the copies.

The positional prior: ``position_weight`` times either the unit vector of the world point
(``direction``, the reference's default, weight 1) or the world point centred on the window and
divided by its RMS spread (``xyz``, scale-free) is appended to each visual token and the
concatenation is L2-normalised before PCA (the reference's ``[token, p / |p|]``). At weight 0 the
tokens go to PCA as they are.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from otas_logs.config.preset import Preset, SpatialConfig
from otas_logs.errors import ShapeError, UsageError
from otas_logs.frames.records import Frame
from otas_logs.models.build import EncoderSet
from otas_logs.models.preprocess import for_encoder, to_uint8_batch
from otas_logs.progress import Progress, no_progress
from otas_logs.stages.cells import CellGeometry, cell_geometry
from otas_logs.stages.joint import (
    TokenMoments,
    WindowStats,
    keyframe_tokens,
    pooled_vectors,
    position_features,
)
from otas_logs.stages.keyframe_store import KeyframeRecord, KeyframeStore
from otas_logs.stages.kmeans import cluster
from otas_logs.stages.reduce import pca_reduce
from otas_logs.stages.voxels import VoxelGrid, VoxelMap, pack_voxel_keys
from otas_logs.stages.window_memory import KEYFRAME_CHUNK, MemoryPlan, WindowMemory, release_free_memory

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
    """Feed keyframes with :meth:`add`; :meth:`finish` closes the last window and returns the map;
    :meth:`close` (or the context manager) removes what was spilled, also on failure.

    ``spatial.window`` keyframes are clustered together (0: all of them). Before the first batch is
    encoded, the memory plan is made (``notify`` is told of it) and the memory the joint passes will
    need is checked against what the device has free (with ``expected_keyframes``, the whole log's
    count; without it, again before each batch as the window grows). Records past
    ``runtime.keyframe_memory_mb`` are spilled to a temporary folder in ``spill_dir``.
    """

    def __init__(
        self,
        preset: Preset,
        encoders: EncoderSet,
        *,
        expected_keyframes: int | None = None,
        spill_dir: Path | None = None,
        progress: Progress | None = None,
        notify: Callable[[str], None] | None = None,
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
        self.store = KeyframeStore(0, spill_dir)
        self.plan: MemoryPlan | None = None
        self._stats = WindowStats()
        self._progress = progress or no_progress
        self._notify = notify

    def __enter__(self) -> OtasSpatial:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self.store.close()

    @contextlib.contextmanager
    def _timed(self, stage: str) -> Iterator[None]:
        start = time.perf_counter()
        yield
        self.encoders.runtime.synchronize()
        self.times.seconds[stage] += time.perf_counter() - start

    def add(self, frames: Sequence[Frame]) -> None:
        """Keyframes of one image size with depth and pose (the caller checks); encoded now, in one batch."""
        if not frames:
            return
        for f in frames:
            if f.depth_m is None or f.world_from_camera is None:
                raise UsageError(f"frame {f.index}: the map needs depth and a camera pose")
        if len({f.rgb.shape[:2] for f in frames}) != 1:
            raise UsageError("keyframes of several sizes in one batch; batch them by image size")
        self._check_memory(len(frames), *frames[0].rgb.shape[:2])
        with self._timed("encoders"):
            images = to_uint8_batch([f.rgb for f in frames], self.device)
            vision = self.encoders.vision.encode(for_encoder(images, self.encoders.vision))
            language = self.encoders.language.encode_dense(for_encoder(images, self.encoders.language))
        with self._timed("geometry"):
            geometry = self._geometry(frames, self.preset.alignment.grid_size)
        grids = [t.float().cpu().numpy() for t in (vision, language)]
        cells = (geometry.points_world_m, geometry.valid, geometry.colors_rgb)
        points, valid, colors = (t.cpu().numpy() for t in cells)
        for i in range(len(frames)):
            record = KeyframeRecord(grids[0][i], grids[1][i], points[i], valid[i], colors[i])
            self.store.append(record)
            self._stats.add(record)
            self.times.keyframes += 1
            if len(self.store) == self.window:
                self._close_window()
        release_free_memory()  # the batch's activations are freed between the records kept

    def finish(self) -> VoxelMap:
        self._close_window()
        return self.grid.finish(self.spatial.voxel_position, consume=True)

    def _check_memory(self, adding: int, height: int, width: int) -> None:
        vision, language = self.encoders.vision, self.encoders.language
        memory = WindowMemory.estimate(
            self.preset,
            math.prod(vision.grid_size(height, width)),
            vision.feature_dim,
            math.prod(language.grid_size(height, width)),
            language.embed_dim,
        )
        total = len(self.store) + adding
        if self.plan is None and self.expected_keyframes is not None:
            total = max(total, self.expected_keyframes)  # the first batch: refuse before any work
        clustered = min(total, self.window) if self.window else total
        memory.check(clustered, self.device)
        if self.plan is None:
            requested = self.preset.runtime.keyframe_memory_mb * 2**20
            self.store.budget_bytes = memory.budget(requested, clustered, self.device)
            known = None if self.expected_keyframes is None else clustered
            folder = self.store.spill_dir or Path(tempfile.gettempdir())
            budget = self.store.budget_bytes
            self.plan = MemoryPlan(
                known, memory.record_bytes, memory.joint_bytes, budget, folder, self.window
            )
            if self._notify is not None:
                self._notify(self.plan.describe())

    def _close_window(self) -> None:
        if not len(self.store):
            return
        try:
            if self._stats.cells >= self.preset.alignment.clusters:  # fewer cells: nothing to cluster
                self._joint_passes()
        finally:
            self.store.clear()
            self._stats = WindowStats()
            self.times.windows += 1

    def _joint_passes(self) -> None:
        a, device, n = self.preset.alignment, self.device, len(self.store)
        stats = self._stats
        centre = stats.centre_spread() if self.spatial.position_mode == "xyz" else None
        if self.grid.origin_m is None and stats.low is not None:  # min_bound: this window's corner
            self.grid.origin_m = (float(stats.low[0]), float(stats.low[1]), float(stats.low[2]))

        def tokens(record: KeyframeRecord) -> torch.Tensor:
            return keyframe_tokens(record, a, self.spatial, device, centre)

        moments = TokenMoments()
        with self._timed("covariance"), self._progress(n, "map: PCA covariance, keyframes") as tick:
            for chunk in _batched(self.store, KEYFRAME_CHUNK):
                moments.add(torch.cat([tokens(r) for r in chunk]))
                for _ in chunk:
                    tick()
        components = min(a.pca_components, moments.dim)
        mean, axes = moments.mean().to(device), moments.axes(components).to(device)
        reduced = torch.empty(stats.cells, components, dtype=torch.float32, device=device)
        keys = torch.empty(stats.cells, dtype=torch.long, device=device)  # each cell's voxel
        origin, size = self.grid.origin_m or (0.0, 0.0, 0.0), self.grid.voxel_size_m
        with self._timed("projection"), self._progress(n, "map: PCA projection, keyframes") as tick:
            offset = 0
            for record in self.store:
                rows = F.normalize((tokens(record) - mean) @ axes, dim=-1)
                valid = torch.from_numpy(record.valid).to(device)
                points = torch.from_numpy(record.points_world_m).to(device)[valid]
                reduced[offset : offset + rows.shape[0]] = rows
                keys[offset : offset + rows.shape[0]] = pack_voxel_keys(points, size, origin)
                offset += rows.shape[0]
                tick()
        iterations = a.kmeans_iterations
        with self._timed("kmeans"), self._progress(iterations, "map: k-means, iterations (at most)") as tick:
            labels = cluster(reduced[None], a, in_place=True, on_iteration=tick)[0]
        del reduced
        release_free_memory()
        with self._timed("voxelisation"):
            width = self.grid.feature_sums.shape[1]
            slots = self.grid.reserve(keys, lambda voxels: WindowMemory.check_voxels(voxels, width, device))
        del keys
        self._pool_and_voxelise(labels, slots)

    def _pool_and_voxelise(self, labels: torch.Tensor, slots: torch.Tensor) -> None:
        a, device = self.preset.alignment, self.device
        with self._progress(len(self.store), "map: pooling and voxels, keyframes") as tick:
            offset = 0
            for record in self.store:
                with self._timed("pooling"):
                    valid = torch.from_numpy(record.valid).to(device)
                    count = int(valid.sum())
                    features = pooled_vectors(record, labels[offset : offset + count], a, device)
                with self._timed("voxelisation"):
                    points = torch.from_numpy(record.points_world_m).to(device)[valid]
                    colors = torch.from_numpy(record.colors_rgb).to(device)[valid]
                    self.grid.accumulate(slots[offset : offset + count], points, features, colors)
                offset += count
                tick()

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
        return cell_geometry(
            depth, rgb, k, poses, d, max_depth_m=self.spatial.max_depth_m, rule=self.spatial.cell_depth
        )


def _batched(records: Iterable[KeyframeRecord], size: int) -> Iterator[list[KeyframeRecord]]:
    """Consecutive lists of ``size`` records (the last one shorter); ``itertools.batched`` is 3.12+."""
    iterator = iter(records)
    while chunk := list(itertools.islice(iterator, size)):
        yield chunk

"""How much memory OTAS Spatial's joint clustering needs, planned and checked before encoding.

The joint passes never hold a window's d x d float32 copies at once (45 MB per keyframe at d = 64).
What they hold:

- per pending keyframe, its record (native encoder grids, cell geometry: about 1 MB at 640x480),
  in memory up to ``runtime.keyframe_memory_mb``, spilled to disk past it;
- per keyframe of the window, while it is clustered: its cells' reduced rows (C_r float32) and labels;
- once: the chunked temporaries (k-means over ``CHUNK_ROWS`` points, a chunk of keyframes' tokens).

Only the last two must fit in memory; a window that cannot is refused with what would fit.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import torch

from otas_logs.config.preset import Preset
from otas_logs.errors import ResourceError
from otas_logs.stages.kmeans import CHUNK_ROWS, local_trials

__all__ = ["KEYFRAME_CHUNK", "MemoryPlan", "WindowMemory", "available_bytes", "release_free_memory"]

_FLOAT = 4
_HEADROOM = 0.9  # leave a tenth of what is free to everything else
KEYFRAME_CHUNK = 2  # keyframes whose tokens are summed together (bigger chunks only cost memory)


@dataclass(frozen=True)
class MemoryPlan:
    keyframes: int | None  # clustered together; None: not known in advance (keyframe gating)
    record_bytes: int
    joint_bytes: int
    budget_bytes: int  # records held in memory up to this
    spill_dir: Path
    window: int = 0  # keyframes per window; 0: all of them in one

    @property
    def held(self) -> int | None:
        """Keyframes whose records stay in memory (None: not known)."""
        if self.keyframes is None:
            return None
        return min(self.keyframes, self.budget_bytes // max(1, self.record_bytes))

    def describe(self) -> str:
        mb = 2**20
        per = (
            f"{self.record_bytes / mb:.2f} MB per keyframe held (encoder grids, cell geometry), "
            f"{self.joint_bytes / mb:.2f} MB in the joint passes"
        )
        if self.keyframes is None or self.held is None:
            return (
                f"memory plan: keyframes not known in advance; {per}; held in memory up to "
                f"{self.budget_bytes / mb:.0f} MB, the rest spilled to {self.spill_dir}"
            )
        if self.held >= self.keyframes:
            where = f"all held in memory ({self.keyframes * self.record_bytes / mb:.0f} MB)"
        else:
            spilled = self.keyframes - self.held
            where = (
                f"{self.held} held in memory ({self.budget_bytes / mb:.0f} MB budget), {spilled} spilled "
                f"to {self.spill_dir} ({spilled * self.record_bytes / mb:.0f} MB)"
            )
        count = f"windows of {self.keyframes} keyframes" if self.window else f"{self.keyframes} keyframes"
        return f"memory plan: {count}; {per}; {where}"


@dataclass(frozen=True)
class WindowMemory:
    record_bytes: int  # one pending keyframe's record
    joint_bytes: int  # per keyframe of a window while it is clustered
    cells: int  # d * d
    work_row_bytes: int  # chunked k-means temporaries per point of a chunk
    chunk_bytes: int  # one chunk of keyframes' tokens or pooled vectors

    @classmethod
    def estimate(
        cls, preset: Preset, vision_cells: int, vision_dim: int, language_cells: int, language_dim: int
    ) -> WindowMemory:
        """From the encoders' native grid sizes (cells) and feature widths."""
        a = preset.alignment
        cells = a.grid_size**2
        record = _FLOAT * (vision_cells * vision_dim + language_cells * language_dim) + cells * 25
        # reduced rows; voxel keys; masks; then, never both at once, the Lloyd steps' labels (with
        # the previous step's and the assigned ones) or k-means++ seeding's float32 distances of its
        # candidates and the closest ones, over all rows (scikit-learn sums whole rows: kmeans.py)
        clustering = max(3 * 8, _FLOAT * (local_trials(a.clusters) + 1))
        joint = cells * (_FLOAT * a.pca_components + 8 + 16 + clustering)
        work_row = 8 * (a.clusters + a.pca_components + local_trials(a.clusters) + 4)
        tokens = KEYFRAME_CHUNK * 3 * _FLOAT * (vision_dim + 3)  # rows, shifted rows, resampled grid
        pooled = 3 * _FLOAT * language_dim  # one keyframe: its cells' CLIP vectors, pooled vectors
        chunk = cells * max(tokens, pooled)
        return cls(record, joint, cells, work_row, chunk)

    def resident_bytes(self, keyframes: int) -> int:
        """What ``keyframes`` clustered together need in memory, their records aside."""
        rows = min(CHUNK_ROWS, keyframes * self.cells)
        return keyframes * self.joint_bytes + rows * self.work_row_bytes + self.chunk_bytes

    def check(self, keyframes: int, device: torch.device) -> None:
        """Refuse when ``keyframes`` cannot be clustered together even with every record spilled."""
        need = self.resident_bytes(keyframes)
        free = int(available_bytes(device) * _HEADROOM)
        if need <= free:
            return
        fixed = need - keyframes * self.joint_bytes  # the chunks' temporaries
        fit = max(1, (free - fixed) // self.joint_bytes)
        raise ResourceError(
            f"OTAS Spatial: clustering {keyframes} keyframes jointly needs about {need / 2**30:.2f} GiB "
            f"on {device} even with their encoder grids spilled to disk, {free / 2**30:.2f} GiB are "
            f"free; cluster in windows (`spatial.window` N, about {fit} keyframes fit) or keep fewer "
            "keyframes (`min_translation_m`, `min_rotation_deg`, `stride`)"
        )

    @staticmethod
    def check_voxels(voxels: int, embed_dim: int, device: torch.device) -> None:
        """Refuse a voxel map that cannot be held: its vector sums and per-voxel sums and counts."""
        need = voxels * (_FLOAT * embed_dim + 8 * 3 + 8 * 3 + 8 + 8)
        free = int(available_bytes(device) * _HEADROOM)
        if need > free:
            raise ResourceError(
                f"OTAS Spatial: the voxel map would hold {voxels} voxels, about {need / 2**30:.2f} GiB on "
                f"{device}, {free / 2**30:.2f} GiB are free; use larger voxels (`spatial.voxel_size_m`) or "
                "keep fewer keyframes (`min_translation_m`, `min_rotation_deg`, `stride`)"
            )

    def budget(self, requested_bytes: int, keyframes: int, device: torch.device) -> int:
        """Bytes of records to hold in memory: the requested budget, less when the host is short."""
        host = int(available_bytes(torch.device("cpu")) * _HEADROOM)
        if device.type == "cpu":
            host -= self.resident_bytes(keyframes)
        return max(0, min(requested_bytes, host // 2))


def available_bytes(device: torch.device) -> int:
    """Memory a new allocation can use on ``device``: free CUDA memory plus torch's unused cache,
    or the host's available memory (Linux ``MemAvailable``, else free pages)."""
    if device.type == "cuda":
        free, _ = torch.cuda.mem_get_info(device)
        return int(free + torch.cuda.memory_reserved(device) - torch.cuda.memory_allocated(device))
    meminfo = Path("/proc/meminfo")
    if meminfo.exists():
        for line in meminfo.read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


def release_free_memory() -> None:
    """Hand freed heap pages back to the system (glibc's ``malloc_trim``; elsewhere nothing).

    Keyframe records stay alive between the encoders' freed activations, so the heap cannot shrink
    from its top and the resident memory keeps the holes; on a 250-keyframe map that is about as
    much again as the records themselves.
    """
    trim = _malloc_trim()
    if trim is not None:
        trim(0)


@functools.cache
def _malloc_trim() -> Callable[[int], int] | None:
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        return cast("Callable[[int], int]", libc.malloc_trim)
    except (OSError, AttributeError):  # not glibc (musl has no malloc_trim)
        return None

"""How much memory one jointly clustered window of OTAS Spatial needs, checked before encoding.

A keyframe waiting for its window holds its native encoder grids and cell geometry. When the
window closes, every keyframe's d x d cells become visual tokens (resampled, normalised, selected,
with the positional term, reduced), CLIP vectors (resampled, selected) and k-means rows; the
estimate counts those float32 copies per cell, which is close to what the stages allocate.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import torch

from otas_logs.config.preset import Preset
from otas_logs.errors import ResourceError

__all__ = ["WindowMemory", "available_bytes"]

_FLOAT = 4
_HEADROOM = 0.9  # leave a tenth of what is free to everything else


@dataclass(frozen=True)
class WindowMemory:
    held_per_keyframe: int  # bytes a pending keyframe holds
    peak_per_keyframe: int  # bytes per keyframe while its window is clustered and pooled

    @classmethod
    def estimate(
        cls, preset: Preset, vision_cells: int, vision_dim: int, language_cells: int, language_dim: int
    ) -> WindowMemory:
        """From the encoders' native grid sizes (cells) and feature widths."""
        a = preset.alignment
        cells = a.grid_size**2
        held = _FLOAT * (vision_cells * vision_dim + language_cells * language_dim + 7 * cells)
        per_cell = 4 * vision_dim + 2 * language_dim + 3 * a.pca_components + 3 * a.clusters + 23
        return cls(held, held + _FLOAT * cells * per_cell)

    def check(self, keyframes: int, pending: int, device: torch.device) -> None:
        """Refuse when ``keyframes`` clustered together would not fit next to ``pending`` held ones."""
        need = keyframes * self.peak_per_keyframe - pending * self.held_per_keyframe
        free = int(available_bytes(device) * _HEADROOM)
        if need <= free:
            return
        fit = max(1, (free + pending * self.held_per_keyframe) // self.peak_per_keyframe)
        raise ResourceError(
            f"OTAS Spatial: clustering {keyframes} keyframes jointly needs about {need / 2**30:.1f} GiB "
            f"on {device}, {free / 2**30:.1f} GiB are free; cluster in windows (--window N, about "
            f"{fit} keyframes fit) or keep fewer keyframes (--min-translation-m, --min-rotation-deg, "
            "--stride)"
        )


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

"""A contact sheet of a labelled log: a grid of sampled frames with their masks coloured over them and
a legend of the class colours, so a reviewer can check a label job at a glance.

Each cell is the frame resized to ``CELL_WIDTH`` (the first frame's aspect ratio), the masks blended
as in ``/otas/overlay/compressed`` (:func:`overlay_labels`, resized by nearest neighbour so the
colours stay exact); the legend is a strip below the grid. Written as PNG: lossless, so the colours
can be checked.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from otas_logs.formats.overlay import overlay_labels
from otas_logs.stages.prompting import PromptSet

__all__ = [
    "CELL_WIDTH",
    "LEGEND_HEIGHT",
    "MAX_FRAMES",
    "cell_size",
    "contact_sheet",
    "grid_shape",
    "sample_indices",
]

MAX_FRAMES = 16
CELL_WIDTH = 320
LEGEND_HEIGHT = 28  # one row of swatches and names
_BACKGROUND = (32, 32, 32)  # RGB of empty cells and the legend strip


def sample_indices(count: int, limit: int = MAX_FRAMES) -> list[int]:
    """Up to ``limit`` frame indices spread evenly over ``count`` frames, first and last included."""
    if count <= limit:
        return list(range(count))
    return sorted({round(i * (count - 1) / (limit - 1)) for i in range(limit)})


def grid_shape(frames: int) -> tuple[int, int]:
    """(rows, columns) of the grid: as square as possible, wider than tall."""
    cols = max(1, math.ceil(math.sqrt(frames)))
    return max(1, math.ceil(frames / cols)), cols


def cell_size(first: np.ndarray) -> tuple[int, int]:
    """(width, height) of every cell, from the first frame's aspect ratio."""
    height, width = first.shape[:2]
    return CELL_WIDTH, max(1, round(CELL_WIDTH * height / width))


def contact_sheet(rgbs: Sequence[np.ndarray], labels: Sequence[np.ndarray], prompts: PromptSet) -> np.ndarray:
    """(H, W, 3) uint8 RGB sheet of the frames ``rgbs`` with their ``labels`` (0 background, i + 1
    class i), in rows of :func:`grid_shape`, and the legend below."""
    import cv2  # noqa: PLC0415

    rows, cols = grid_shape(len(rgbs))
    width, height = cell_size(rgbs[0]) if rgbs else (CELL_WIDTH, CELL_WIDTH * 3 // 4)
    sheet = np.empty((rows * height + LEGEND_HEIGHT, cols * width, 3), dtype=np.uint8)
    sheet[:] = _BACKGROUND
    colors = [c.color for c in prompts.classes]
    for i, (rgb, lab) in enumerate(zip(rgbs, labels, strict=True)):
        small = cv2.resize(rgb, (width, height), interpolation=cv2.INTER_AREA)
        small_labels = cv2.resize(np.asarray(lab, np.uint8), (width, height), interpolation=cv2.INTER_NEAREST)
        r, c = divmod(i, cols)
        sheet[r * height : (r + 1) * height, c * width : (c + 1) * width] = overlay_labels(
            small, small_labels, colors
        )
    _legend(sheet[rows * height :], prompts)
    return sheet


def _legend(strip: np.ndarray, prompts: PromptSet) -> None:
    """Swatches and class names, left to right, drawn into ``strip`` (a view of the sheet)."""
    import cv2  # noqa: PLC0415

    x, size = 6, LEGEND_HEIGHT - 10
    for c in prompts.classes:
        if x + size >= strip.shape[1]:
            break  # more classes than the sheet is wide: the rest are in classes.json
        cv2.rectangle(strip, (x, 5), (x + size, 5 + size), tuple(int(v) for v in c.color), thickness=-1)
        x += size + 4
        cv2.putText(strip, c.name, (x, 5 + size - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (235, 235, 235), 1)
        x += cv2.getTextSize(c.name, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)[0][0] + 14

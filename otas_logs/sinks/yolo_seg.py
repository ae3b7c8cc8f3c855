"""``label --format yolo``: index masks as Ultralytics YOLO segmentation labels.

Ultralytics finds an image's labels by replacing ``/images/`` with ``/labels/`` in its path and the
suffix with ``.txt``, so ``images/<log>/<stamp>.jpg`` gets ``labels/<log>/<stamp>.txt``: one line
per region, ``class x1 y1 x2 y2 ...`` with the class 0-based (mask id - 1) and the vertices
normalised by the image's width and height. ``data.yaml`` (no ``path``: Ultralytics then resolves
``train`` and ``val`` against the file's own folder) names the classes.

A YOLO polygon has no holes: a region's holes are joined to its outline by a cut that goes there
and back along the same segment (so it adds no area), as Ultralytics' own converters do; a filled
polygon then leaves the hole empty. Regions and holes smaller than ``min_area_px`` are dropped
(specks: a region vanishes, a hole is filled).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["MIN_AREA_PX", "data_yaml", "mask_polygons", "yolo_lines"]

MIN_AREA_PX = 16.0


def mask_polygons(binary: np.ndarray, min_area_px: float = MIN_AREA_PX) -> list[np.ndarray]:
    """(H, W) bool -> polygons (K, 2) in pixel coordinates (x, y), each region's holes joined in."""
    import cv2  # noqa: PLC0415

    contours, hierarchy = cv2.findContours(binary.astype(np.uint8), cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    if hierarchy is None:
        return []
    links = hierarchy[0]  # next, previous, first child, parent
    out = []
    for i, contour in enumerate(contours):
        if links[i][3] != -1 or _area(contour) < min_area_px:  # a hole, or a speck
            continue
        holes, child = [], links[i][2]
        while child != -1:
            if _area(contours[child]) >= min_area_px:
                holes.append(contours[child].reshape(-1, 2))
            child = links[child][0]
        out.append(_joined(contour.reshape(-1, 2), holes))
    return out


def _area(contour: np.ndarray) -> float:
    """The pixels a contour encloses, its own included (by Pick's theorem on the pixel centres:
    one pixel counts 1, a line of n pixels n, where OpenCV's contourArea gives 0)."""
    import cv2  # noqa: PLC0415

    return float(cv2.contourArea(contour)) + float(cv2.arcLength(contour, True)) / 2 + 1


def _joined(outline: np.ndarray, holes: list[np.ndarray]) -> np.ndarray:
    """The outline with each hole spliced in at the outline vertex nearest to it, there and back."""
    inserts: dict[int, list[np.ndarray]] = {}
    for hole in holes:
        d = ((outline[:, None, :].astype(np.int64) - hole[None, :, :]) ** 2).sum(axis=2)
        at, start = np.unravel_index(int(np.argmin(d)), d.shape)
        loop = np.concatenate([hole[start:], hole[: start + 1]])  # around the hole, back to its start
        inserts.setdefault(int(at), []).append(np.concatenate([loop, outline[at : at + 1]]))
    parts = []
    for i in range(len(outline)):
        parts.append(outline[i : i + 1])
        parts += inserts.get(i, [])
    return np.concatenate(parts).astype(np.float64)


def yolo_lines(labels: np.ndarray, classes: int, min_area_px: float = MIN_AREA_PX) -> list[str]:
    """An index mask (0 background, 1..classes, 255 ignore) as YOLO segmentation label lines."""
    h, w = labels.shape
    lines = []
    for class_id in range(1, classes + 1):
        for polygon in mask_polygons(labels == class_id, min_area_px):
            if len(polygon) < 3:
                continue
            xy = polygon / np.array([w, h], dtype=np.float64)
            lines.append(f"{class_id - 1} " + " ".join(f"{v:.6f}" for v in xy.reshape(-1)))
    return lines


def data_yaml(class_names: Sequence[str]) -> str:
    """The dataset's ``data.yaml``: every image for training and validation (split as you need)."""
    lines = ["# written by otas-logs label, YOLO format: split train/val as you need", "train: images"]
    lines += ["val: images", "names:"]
    lines += [f"  {i}: {_quoted(name)}" for i, name in enumerate(class_names)]
    return "\n".join(lines) + "\n"


def _quoted(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'

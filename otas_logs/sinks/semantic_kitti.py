"""Labelled scans as a SemanticKITTI sequence folder, the layout LiDAR segmentation code reads.

One folder per log and scan topic::

    velodyne/000000.bin     float32 x y z intensity per point, the scan's own points in the LiDAR
                            frame at the scan's stamp (deskewed: each point moved with the TF at
                            its time), intensity as the driver gave it (SemanticKITTI's is 0..1)
    labels/000000.label     uint32 per point: the class in the low 16 bits, instance 0 in the high
                            16: 0 unlabelled (no camera saw the point: ignored in training), 1..N
                            the classes in the classes file's order, N + 1 background (a camera
                            saw it and no class passed there)
    poses.txt               per scan, the LiDAR pose in the first scan's LiDAR frame: 3x4, row-major
    calib.txt               ``Tr``: identity (the poses are the LiDAR's own, not a camera's)
    times.txt               seconds of each scan after the first
    stamps.txt              each scan's header stamp, integer nanoseconds
    semantic-kitti.yaml     the class map as semantic-kitti-api's config: labels, color_map (BGR),
                            learning_map, learning_map_inv, learning_ignore (0 ignored)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from otas_logs.stages.point_labels import LabelledScan
from otas_logs.stages.prompting import PromptSet

__all__ = ["SemanticKittiWriter", "lidar_folder_key"]


def lidar_folder_key(topic: str) -> str:
    """A scan topic as one folder name: ``/ouster/points`` -> ``ouster_points``."""
    key = "".join(c if c.isalnum() or c in "-_" else "_" for c in topic.strip("/"))
    return key or "lidar"


class SemanticKittiWriter:
    """Append labelled scans of one topic to ``folder``; :meth:`finish` writes the text files."""

    def __init__(self, folder: Path, prompts: PromptSet) -> None:
        self.folder, self.prompts = folder, prompts
        for sub in ("velodyne", "labels"):
            (folder / sub).mkdir(parents=True, exist_ok=True)
        self._poses: list[np.ndarray] = []
        self._stamps: list[int] = []

    @property
    def count(self) -> int:
        return len(self._stamps)

    def add(self, labelled: LabelledScan) -> tuple[str, str]:
        """Write one scan; returns its ``.bin`` and ``.label`` paths relative to ``folder``."""
        scan, name = labelled.scan, f"{self.count:06d}"
        lidar_from_world = np.linalg.inv(scan.world_from_lidar)
        xyz = scan.points_world_m @ lidar_from_world[:3, :3].T + lidar_from_world[:3, 3]
        points = np.zeros((len(xyz), 4), dtype=np.float32)
        points[:, :3] = xyz
        if scan.cloud.intensity is not None:
            points[:, 3] = scan.cloud.intensity
        bin_rel, label_rel = f"velodyne/{name}.bin", f"labels/{name}.label"
        points.astype("<f4").tofile(self.folder / bin_rel)
        self.file_labels(labelled).astype("<u4").tofile(self.folder / label_rel)
        self._poses.append(scan.world_from_lidar)
        self._stamps.append(scan.stamp_ns)
        return bin_rel, label_rel

    @property
    def background_id(self) -> int:
        return len(self.prompts.classes) + 1

    def file_labels(self, labelled: LabelledScan) -> np.ndarray:
        """0 where no camera saw the point, the class, or background where none passed."""
        labels = labelled.labels
        seen_background = (labels.view >= 0) & (labels.label == 0)
        return np.where(seen_background, self.background_id, labels.label).astype(np.uint32)

    def finish(self) -> None:
        first = np.linalg.inv(self._poses[0]) if self._poses else np.eye(4)
        rows = [" ".join(f"{v:.9e}" for v in (first @ pose)[:3].reshape(-1)) for pose in self._poses]
        _write(self.folder / "poses.txt", rows)
        _write(self.folder / "calib.txt", ["Tr: " + " ".join(f"{v:.9e}" for v in np.eye(4)[:3].reshape(-1))])
        start = self._stamps[0] if self._stamps else 0
        _write(self.folder / "times.txt", [f"{(s - start) / 1e9:.9e}" for s in self._stamps])
        _write(self.folder / "stamps.txt", [str(s) for s in self._stamps])
        _write(self.folder / "semantic-kitti.yaml", self._config())

    def _config(self) -> list[str]:
        classes = [("unlabelled", (0, 0, 0))] + [(c.name, c.color) for c in self.prompts.classes]
        classes.append(("background", (128, 128, 128)))
        lines = ["labels:"]
        lines += [f"  {i}: {_quoted(name)}" for i, (name, _) in enumerate(classes)]
        lines += ["color_map: # bgr"]
        lines += [f"  {i}: [{b}, {g}, {r}]" for i, (_, (r, g, b)) in enumerate(classes)]
        for key in ("learning_map", "learning_map_inv"):
            lines += [f"{key}:"] + [f"  {i}: {i}" for i in range(len(classes))]
        lines += ["learning_ignore:"] + [
            f"  {i}: {'true' if i == 0 else 'false'}" for i in range(len(classes))
        ]
        return lines


def _quoted(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _write(path: Path, lines: list[str]) -> None:
    path.write_text("".join(line + "\n" for line in lines), encoding="utf-8")

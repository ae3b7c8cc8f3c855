"""The Rerun recording of a voxel map: an explicit stream saved to a file.

Static entities: ``world/map/rgb``, ``world/map/features_pca`` (a 3-component PCA of the voxel
vectors as colours) and ``world/map/labels`` (class ids with an annotation context) as Points3D at
the voxel centres; ``world/trajectory``: the keyframe camera path. On the ``stamp`` timeline (the
keyframes' header stamps, ns): ``world/camera`` pose, its pinhole and colour image (several
cameras: ``world/cameras/<key>`` each, ``blueprints.CameraEntities``). The file's default
blueprint (``blueprints.map_blueprint``) shows the rgb layer and hides the other two.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from otas_logs.formats.provenance import Provenance
from otas_logs.frames.records import Frame
from otas_logs.geometry.camera import CameraIntrinsics
from otas_logs.sinks.blueprints import (
    MAP_LABELS,
    MAP_PCA,
    MAP_RGB,
    TRAJECTORY,
    CameraEntities,
    camera_entities,
    map_blueprint,
)
from otas_logs.sinks.rerun_recording import log_camera, open_stream
from otas_logs.stages.voxel_scores import VoxelScores
from otas_logs.stages.voxels import VoxelMap

__all__ = ["MapRecording", "feature_pca_colors"]


def feature_pca_colors(features: torch.Tensor) -> np.ndarray:
    """(V, E) -> (V, 3) uint8: the top three principal components, each min-max scaled to 0..255."""
    if features.shape[0] < 2:
        return np.full((features.shape[0], 3), 128, dtype=np.uint8)
    x = features.double() - features.double().mean(0, keepdim=True)
    _, vectors = torch.linalg.eigh(x.T @ x)
    axes = vectors[:, -3:].flip(-1)
    if axes.shape[1] < 3:
        axes = torch.nn.functional.pad(axes, (0, 3 - axes.shape[1]))
    projected = x @ axes
    low, high = projected.amin(0), projected.amax(0)
    scaled = (projected - low) / (high - low).clamp_min(1e-12)
    return (scaled * 255).round().to(torch.uint8).cpu().numpy()


class MapRecording:
    def __init__(
        self,
        path: Path,
        *,
        recording_id: str,
        provenance: Provenance,
        keyframes: bool = True,
        cameras: Sequence[str] = (),
    ) -> None:
        """``keyframes``: whether ``log_keyframe`` will be called (the layout has a keyframe view);
        ``cameras``: the names of the keyframes' cameras (several: a keyframe view each)."""
        import rerun as rr  # noqa: PLC0415

        self._rr = rr
        self._paths = camera_entities(list(cameras)) if len(cameras) > 1 else {}
        self.rec = open_stream(
            path,
            recording_id=recording_id,
            title="otas-logs voxel map",
            provenance=provenance,
            warning="RANDOM WEIGHTS: this map checks the pipeline; its labels are not results.",
            blueprint=map_blueprint(keyframes=keyframes, cameras=list(self._paths.values())),
        )
        self._intrinsics: dict[str, CameraIntrinsics] = {}
        self._closed = False

    def log_keyframe(self, frame: Frame) -> None:
        paths = self._paths.get(frame.camera, CameraEntities(""))
        self._intrinsics[paths.key] = log_camera(self.rec, frame, self._intrinsics.get(paths.key), paths)

    def log_map(
        self,
        voxels: VoxelMap,
        scores: VoxelScores | None,
        colors_by_class: list[tuple[int, int, int]],
        trajectory_m: np.ndarray,
    ) -> None:
        """``trajectory_m``: (T, 3) camera positions of the keyframes."""
        rr, rec = self._rr, self.rec
        centers = voxels.points_m.cpu().numpy()
        radius = voxels.voxel_size_m / 2
        rec.log(
            MAP_RGB,
            rr.Points3D(centers, colors=voxels.colors_rgb.cpu().numpy(), radii=radius),
            static=True,
        )
        rec.log(
            MAP_PCA,
            rr.Points3D(centers, colors=feature_pca_colors(voxels.features), radii=radius),
            static=True,
        )
        if scores is not None:
            infos = [rr.AnnotationInfo(id=0, label="none", color=(90, 90, 90))]
            infos += [
                rr.AnnotationInfo(id=i + 1, label=name, color=color)
                for i, (name, color) in enumerate(zip(scores.class_names, colors_by_class, strict=True))
            ]
            rec.log(MAP_LABELS, rr.AnnotationContext(infos), static=True)
            labels = scores.labels.cpu().numpy().astype(np.uint16)
            rec.log(MAP_LABELS, rr.Points3D(centers, class_ids=labels, radii=radius), static=True)
        if len(trajectory_m) > 1:
            rec.log(TRAJECTORY, rr.LineStrips3D([trajectory_m]), static=True)

    def close(self) -> None:
        """Flush and detach the file (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self.rec.flush()
        self.rec.disconnect()

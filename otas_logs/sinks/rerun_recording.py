"""The Rerun recording of an annotation run: an explicit stream saved to a file, no viewer needed.

Timelines come from the log: ``stamp`` (the colour image's header stamp, ns) and ``frame``
(sequence); the SDK's wall-clock ``log_time`` is switched off. Entities (paths in
``sinks.blueprints``):
- ``world``: right-handed, z up (ROS world frames);
- ``world/camera``: the camera pose (``world_from_camera``) when known;
- ``world/camera/image``: pinhole intrinsics (RDF optical frame) and the static annotation context;
- ``world/camera/image/{rgb,depth,segmentation}``: the frame, depth in metres, class ids (drawn at
  half opacity over the colour);
- ``world/camera/points``: every 4th depth pixel back-projected, coloured from the frame;
- ``world/trajectory``: the camera positions as one static line, written on close;
- ``similarity/<class>``: the normalised score map upsampled to the frame, as a turbo heat map;
- ``coverage/<class>``: % of pixels, drawn in the class colour;
- ``otas/provenance``: what made the recording (a JSON text document, static).
Several cameras: each camera's entities under ``world/cameras/<key>``, its path at
``world/trajectories/<key>`` and its maps at ``similarity/<key>/<class>``, ``coverage/<key>/<class>``
(``blueprints.CameraEntities``). The file's default blueprint (``blueprints.annotation_blueprint``)
lays these out, with a view per camera.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from otas_logs.formats.provenance import Provenance
from otas_logs.frames.records import Frame
from otas_logs.geometry.camera import CameraIntrinsics
from otas_logs.sinks.blueprints import (
    PROVENANCE,
    WORLD,
    CameraEntities,
    annotation_blueprint,
    camera_entities,
    lidar_path,
)
from otas_logs.stages.point_labels import LabelledScan
from otas_logs.stages.prompting import PromptSet

__all__ = [
    "RerunRecording",
    "depth_points",
    "heat_map",
    "log_camera",
    "open_stream",
]

POINT_STRIDE = 4  # every 4th pixel each way: 1/16 of the depth, enough to see the scene in 3D
SEGMENTATION_OPACITY = 0.5  # the colour stays readable under the classes


def open_stream(
    path: Path,
    *,
    recording_id: str,
    title: str,
    provenance: Provenance,
    warning: str,
    blueprint: Any = None,
) -> Any:
    """A recording stream saved to ``path`` with ``blueprint`` as its default layout, log time from
    the log only, provenance as a document; ``warning`` is shown in bold when the provenance says
    random weights."""
    import rerun as rr  # noqa: PLC0415

    rec = rr.RecordingStream("otas-logs", recording_id=recording_id)
    rec.set_log_time_enabled(False)  # log time, never the wall clock
    # save's default_blueprint writes a Blueprint store into the file; send_blueprint after save does not
    rec.save(str(path), default_blueprint=blueprint)
    heading = f"# {title}\n\n" + (f"**{warning}**\n\n" if provenance.random_weights else "")
    text = heading + "```json\n" + json.dumps(provenance.as_dict(), indent=2) + "\n```\n"
    rec.log(PROVENANCE, rr.TextDocument(text, media_type="text/markdown"), static=True)
    rec.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    return rec


def log_camera(
    rec: Any, frame: Frame, previous: CameraIntrinsics | None, paths: CameraEntities | None = None
) -> CameraIntrinsics:
    """A frame on the ``stamp`` and ``frame`` timelines: camera pose, pinhole (when it changed) and
    the colour image, at ``paths`` (default: ``world/camera``); returns the intrinsics now logged."""
    import rerun as rr  # noqa: PLC0415

    paths = paths or CameraEntities("")
    rec.set_time("stamp", timestamp=np.datetime64(frame.stamp_ns, "ns"))
    rec.set_time("frame", sequence=frame.index)
    if frame.world_from_camera is not None:
        pose = frame.world_from_camera
        rec.log(paths.root, rr.Transform3D(translation=pose[:3, 3], mat3x3=pose[:3, :3]))
    k = frame.intrinsics
    if k != previous:
        pinhole = rr.Pinhole(
            image_from_camera=k.k, width=k.width, height=k.height, camera_xyz=rr.ViewCoordinates.RDF
        )
        rec.log(paths.image, pinhole)
    rec.log(paths.rgb, rr.Image(frame.rgb, color_model="RGB").compress(jpeg_quality=85))
    return k


def heat_map(scores: np.ndarray, height: int, width: int) -> np.ndarray:
    """A (d, d) score map -> (height, width, 3) uint8 RGB: bilinearly upsampled to the frame, scores
    clipped to 0..1 (the minmax normalisation's range, so colours compare across frames), turbo."""
    full = cv2.resize(scores.astype(np.float32), (width, height), interpolation=cv2.INTER_LINEAR)
    grey = np.round(np.clip(full, 0.0, 1.0) * 255.0).astype(np.uint8)
    return cv2.applyColorMap(grey, cv2.COLORMAP_TURBO)[:, :, ::-1]  # OpenCV's BGR to RGB


def depth_points(
    depth_m: np.ndarray, rgb: np.ndarray, k: CameraIntrinsics, stride: int = POINT_STRIDE
) -> tuple[np.ndarray, np.ndarray]:
    """Every ``stride``-th pixel with a finite, positive depth -> ((N, 3) float32 points in the
    optical frame, (N, 3) uint8 colours from ``rgb``)."""
    z = depth_m[::stride, ::stride].astype(np.float32)
    v, u = np.mgrid[0 : depth_m.shape[0] : stride, 0 : depth_m.shape[1] : stride].astype(np.float32)
    valid = np.isfinite(z) & (z > 0)
    z = z[valid]
    x = (u[valid] - k.cx) / k.fx * z
    y = (v[valid] - k.cy) / k.fy * z
    colours = rgb[::stride, ::stride][valid]
    return np.stack([x, y, z], axis=1), np.ascontiguousarray(colours, dtype=np.uint8)


class RerunRecording:
    """``cameras``: the names of the cameras whose frames are logged (``Frame.camera``); one camera
    (or none given) keeps the single-camera paths."""

    def __init__(
        self,
        path: Path,
        *,
        recording_id: str,
        prompts: PromptSet | None,
        provenance: Provenance,
        cameras: Sequence[str] = (),
    ):
        import rerun as rr  # noqa: PLC0415

        self._rr = rr
        self.prompts = prompts
        classes = prompts.classes if prompts is not None else ()
        self._paths = camera_entities(list(cameras)) if len(cameras) > 1 else {}
        entities = list(self._paths.values()) or [CameraEntities("")]
        self.rec = open_stream(
            path,
            recording_id=recording_id,
            title="otas-logs annotation",
            provenance=provenance,
            warning="RANDOM WEIGHTS: these masks check the pipeline; they are not segmentation results.",
            blueprint=annotation_blueprint([c.name for c in classes], entities),
        )
        for paths in entities:
            if prompts is not None:
                # background fully transparent: only the classes tint the colour image under them
                infos = [rr.AnnotationInfo(id=0, label="background", color=(0, 0, 0, 0))]
                infos += [
                    rr.AnnotationInfo(id=i + 1, label=c.name, color=c.color)
                    for i, c in enumerate(prompts.classes)
                ]
                self.rec.log(paths.image, rr.AnnotationContext(infos), static=True)
            for c in classes:  # the plot's series in the class colours, not the viewer's palette
                series = rr.SeriesLines(colors=[c.color], names=[paths.titled(c.name)])
                self.rec.log(paths.coverage(c.name), series, static=True)
        self._intrinsics: dict[str, CameraIntrinsics] = {}
        self._lidar_paths: set[str] = set()
        self._positions: dict[CameraEntities, list[np.ndarray]] = {p: [] for p in entities}
        self._closed = False

    def _paths_of(self, frame: Frame) -> CameraEntities:
        if not self._paths:
            return next(iter(self._positions))
        return self._paths[frame.camera]

    def log_frame(self, frame: Frame, labels: np.ndarray | None, similarity: np.ndarray | None) -> None:
        """``labels``: (H, W) uint8; ``similarity``: (C, d, d) normalised scores."""
        rr, rec = self._rr, self.rec
        paths = self._paths_of(frame)
        self._intrinsics[paths.key] = log_camera(rec, frame, self._intrinsics.get(paths.key), paths)
        if frame.world_from_camera is not None:
            self._positions[paths].append(frame.world_from_camera[:3, 3].copy())
        if frame.depth_m is not None:
            depth = np.nan_to_num(frame.depth_m, nan=0.0, posinf=0.0).astype(np.float32)
            rec.log(paths.depth, rr.DepthImage(depth, meter=1.0, colormap="turbo"))
            if frame.depth_m.shape == frame.rgb.shape[:2]:  # registered depth: the colours belong
                xyz, colours = depth_points(depth, frame.rgb, frame.intrinsics)
                rec.log(paths.points, rr.Points3D(xyz, colors=colours, radii=rr.Radius.ui_points(2.0)))
        if labels is None or self.prompts is None or similarity is None:
            return
        rec.log(paths.segmentation, rr.SegmentationImage(labels, opacity=SEGMENTATION_OPACITY))
        height, width = frame.rgb.shape[:2]
        for i, c in enumerate(self.prompts.classes):
            heat = heat_map(similarity[i], height, width)
            rec.log(paths.similarity(c.name), rr.Image(heat, color_model="RGB").compress(jpeg_quality=85))
            rec.log(paths.coverage(c.name), rr.Scalars(100.0 * float(np.mean(labels == i + 1))))

    def log_scan(self, labelled: LabelledScan) -> None:
        """A labelled scan at ``world/lidar/<topic>``: its points where they were, coloured by class
        (unlabelled grey), on the ``stamp`` timeline."""
        rr, rec, scan = self._rr, self.rec, labelled.scan
        path = lidar_path(scan.topic)
        if path not in self._lidar_paths:
            self._lidar_paths.add(path)
            rec.log(path, rr.AnnotationContext(self._point_classes()), static=True)
        rec.set_time("stamp", timestamp=np.datetime64(scan.stamp_ns, "ns"))
        points = rr.Points3D(
            scan.points_world_m.astype(np.float32),
            class_ids=labelled.labels.label,
            radii=rr.Radius.ui_points(2.0),
        )
        rec.log(path, points)

    def _point_classes(self) -> list[Any]:
        rr = self._rr
        infos = [rr.AnnotationInfo(id=0, label="unlabelled", color=(150, 150, 150))]
        classes = self.prompts.classes if self.prompts is not None else ()
        return infos + [
            rr.AnnotationInfo(id=i + 1, label=c.name, color=c.color) for i, c in enumerate(classes)
        ]

    def close(self) -> None:
        """Log the trajectories, flush and detach the file (idempotent: also run on failure)."""
        if self._closed:
            return
        self._closed = True
        rr = self._rr
        for paths, positions in self._positions.items():
            if len(positions) > 1:  # one static line: cheap, and the whole path shows at any time
                self.rec.log(paths.trajectory, rr.LineStrips3D([np.stack(positions)]), static=True)
        self.rec.flush()
        self.rec.disconnect()

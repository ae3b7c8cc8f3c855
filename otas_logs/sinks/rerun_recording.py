"""The Rerun recording of an annotation run: an explicit stream saved to a file, no viewer needed.

Timelines come from the log: ``stamp`` (the colour image's header stamp, ns) and ``frame``
(sequence); the SDK's wall-clock ``log_time`` is switched off. Entities:
- ``world/camera``: the camera pose (``world_from_camera``) when known;
- ``world/camera/image``: pinhole intrinsics (RDF optical frame) and the static annotation context;
- ``world/camera/image/{rgb,depth,segmentation}``: the frame, depth in metres, class ids;
- ``similarity/<class>``: the d x d normalised score map; ``coverage/<class>``: % of pixels;
- ``otas/provenance``: what made the recording (a JSON text document, static).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from otas_logs.frames.records import Frame
from otas_logs.geometry.camera import CameraIntrinsics
from otas_logs.stages.prompting import PromptSet

__all__ = ["CAMERA", "IMAGE", "RerunRecording", "log_camera", "open_stream"]

CAMERA = "world/camera"
IMAGE = f"{CAMERA}/image"


def open_stream(
    path: Path, *, recording_id: str, title: str, provenance: dict[str, Any], warning: str
) -> Any:
    """A recording stream saved to ``path``, log time from the log only, provenance as a document;
    ``warning`` is shown in bold when the provenance says random weights."""
    import rerun as rr  # noqa: PLC0415

    rec = rr.RecordingStream("otas-logs", recording_id=recording_id)
    rec.set_log_time_enabled(False)  # log time, never the wall clock
    rec.save(str(path))
    heading = f"# {title}\n\n" + (f"**{warning}**\n\n" if provenance.get("random_weights") else "")
    text = heading + "```json\n" + json.dumps(provenance, indent=2, default=str) + "\n```\n"
    rec.log("otas/provenance", rr.TextDocument(text, media_type="text/markdown"), static=True)
    return rec


def log_camera(rec: Any, frame: Frame, previous: CameraIntrinsics | None) -> CameraIntrinsics:
    """A frame on the ``stamp`` and ``frame`` timelines: camera pose, pinhole (when it changed) and
    the colour image; returns the intrinsics now logged."""
    import rerun as rr  # noqa: PLC0415

    rec.set_time("stamp", timestamp=np.datetime64(frame.stamp_ns, "ns"))
    rec.set_time("frame", sequence=frame.index)
    if frame.world_from_camera is not None:
        pose = frame.world_from_camera
        rec.log(CAMERA, rr.Transform3D(translation=pose[:3, 3], mat3x3=pose[:3, :3]))
    k = frame.intrinsics
    if k != previous:
        pinhole = rr.Pinhole(
            image_from_camera=k.k, width=k.width, height=k.height, camera_xyz=rr.ViewCoordinates.RDF
        )
        rec.log(IMAGE, pinhole)
    rec.log(f"{IMAGE}/rgb", rr.Image(frame.rgb, color_model="RGB").compress(jpeg_quality=85))
    return k


class RerunRecording:
    def __init__(
        self, path: Path, *, recording_id: str, prompts: PromptSet | None, provenance: dict[str, Any]
    ):
        import rerun as rr  # noqa: PLC0415

        self._rr = rr
        self.prompts = prompts
        self.rec = open_stream(
            path,
            recording_id=recording_id,
            title="otas-logs annotation",
            provenance=provenance,
            warning="RANDOM WEIGHTS: these masks check the pipeline; they are not segmentation results.",
        )
        if prompts is not None:
            infos = [rr.AnnotationInfo(id=0, label="background", color=(0, 0, 0))]
            infos += [
                rr.AnnotationInfo(id=i + 1, label=c.name, color=c.color)
                for i, c in enumerate(prompts.classes)
            ]
            self.rec.log(IMAGE, rr.AnnotationContext(infos), static=True)
        self._intrinsics: CameraIntrinsics | None = None

    def log_frame(self, frame: Frame, labels: np.ndarray | None, similarity: np.ndarray | None) -> None:
        """``labels``: (H, W) uint8; ``similarity``: (C, d, d) normalised scores."""
        rr, rec = self._rr, self.rec
        self._intrinsics = log_camera(rec, frame, self._intrinsics)
        if frame.depth_m is not None:
            depth = np.nan_to_num(frame.depth_m, nan=0.0, posinf=0.0).astype(np.float32)
            rec.log(f"{IMAGE}/depth", rr.DepthImage(depth, meter=1.0))
        if labels is None or self.prompts is None or similarity is None:
            return
        rec.log(f"{IMAGE}/segmentation", rr.SegmentationImage(labels))
        for i, c in enumerate(self.prompts.classes):
            rec.log(f"similarity/{c.name}", rr.Image(similarity[i].astype(np.float32), color_model="L"))
            rec.log(f"coverage/{c.name}", rr.Scalars(100.0 * float(np.mean(labels == i + 1))))

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()

"""The sample rover's cameras: where each is mounted and the topics it publishes.

The first camera is the RealSense-style ``/camera`` looking ahead (the only one by default); a
second, ``/camera_left``, is mounted beside it turned 55 degrees to the left, and a third,
``/camera_right``, turned 55 degrees to the right, so they see different parts of the scene.
Each publishes colour, registered depth, camera info and its ground-truth class image in its own
optical frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from otas_logs.geometry.transforms import RigidTransform, quat_from_rpy
from otas_logs.sample import topics as T
from otas_logs.sample.trajectory import CAMERA_LINK_FRAME, OPTICAL_FRAME, camera_mount

__all__ = ["MAX_CAMERAS", "SampleCamera", "sample_cameras"]

MAX_CAMERAS = 3
_SIDE_YAW_DEG = 55.0


@dataclass(frozen=True)
class SampleCamera:
    namespace: str  # "/camera": the name `otas-logs info` gives the camera
    link_frame: str
    optical_frame: str
    base_from_link: RigidTransform
    link_from_optical: RigidTransform
    semantic_topic: str  # its ground truth (mono8 class ids, in its optical frame)

    @property
    def color_topic(self) -> str:
        return f"{self.namespace}/color/image_raw"

    @property
    def color_compressed_topic(self) -> str:
        return f"{self.color_topic}/compressed"

    @property
    def depth_topic(self) -> str:
        return f"{self.namespace}/aligned_depth_to_color/image_raw"

    @property
    def camera_info_topic(self) -> str:
        return f"{self.namespace}/color/camera_info"


def sample_cameras(count: int) -> tuple[SampleCamera, ...]:
    """The first ``count`` cameras (1 to 3)."""
    base_from_link, link_from_optical = camera_mount()
    front = SampleCamera(
        "/camera", CAMERA_LINK_FRAME, OPTICAL_FRAME, base_from_link, link_from_optical, T.SEMANTIC_TOPIC
    )
    sides = [
        SampleCamera(
            f"/camera_{side}",
            f"camera_{side}_link",
            f"camera_{side}_color_optical_frame",
            RigidTransform(
                (0.2, sign * 0.12, 1.2),
                tuple(quat_from_rpy(0.0, np.deg2rad(8.0), sign * np.deg2rad(_SIDE_YAW_DEG))),
            ),
            link_from_optical,
            f"/camera_{side}/ground_truth/semantic",
        )
        for side, sign in (("left", 1.0), ("right", -1.0))
    ]
    return (front, *sides)[:count]

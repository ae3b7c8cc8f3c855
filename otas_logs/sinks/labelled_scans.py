"""Labelled LiDAR scans as ``sensor_msgs/PointCloud2`` on ``/otas/lidar/<scan topic>``.

Each labelled scan keeps the points the sensor gave (in its own frame and stamp, so Foxglove and
Rerun place it with the log's TF), with the scan's intensity and two fields added: ``label``
(uint16: 0 unlabelled, i + 1 class i) and ``score`` (float32, the deciding camera's score; NaN
where no camera saw the point).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from otas_logs.ros import messages as msgs
from otas_logs.sources.pointcloud import PointCloud
from otas_logs.stages.point_labels import PointLabels

__all__ = ["LABELLED_SCAN_TYPE", "LIDAR_PREFIX", "labelled_cloud", "labelled_scan_msg", "labelled_topic"]

LIDAR_PREFIX = "/otas/lidar"
LABELLED_SCAN_TYPE = "sensor_msgs/msg/PointCloud2"
_LAYOUT = np.dtype(
    [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("intensity", "<f4"), ("label", "<u2"), ("score", "<f4")]
)


def labelled_topic(scan_topic: str) -> str:
    """``/velodyne_points`` -> ``/otas/lidar/velodyne_points``."""
    return f"{LIDAR_PREFIX}/{scan_topic.strip('/')}"


def labelled_cloud(cloud: PointCloud, labels: PointLabels) -> np.ndarray:
    out = np.zeros(len(cloud), dtype=_LAYOUT)
    out["x"], out["y"], out["z"] = cloud.xyz_m.T
    if cloud.intensity is not None:
        out["intensity"] = cloud.intensity
    out["label"], out["score"] = labels.label, labels.score
    return out


def labelled_scan_msg(cloud: PointCloud, labels: PointLabels) -> Any:
    return msgs.point_cloud_msg(labelled_cloud(cloud, labels), cloud.stamp_ns, cloud.frame_id)

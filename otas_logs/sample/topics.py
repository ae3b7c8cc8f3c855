"""Topic names, types and timing of the sample bag (a RealSense-style camera on a small rover)."""

from __future__ import annotations

__all__ = [
    "CAMERA_INFO_TOPIC",
    "COLOR_COMPRESSED_TOPIC",
    "COLOR_TOPIC",
    "DEPTH_TOPIC",
    "ODOM_TOPIC",
    "SEMANTIC_TOPIC",
    "TF_STATIC_TOPIC",
    "TF_TOPIC",
]

COLOR_TOPIC = "/camera/color/image_raw"
COLOR_COMPRESSED_TOPIC = "/camera/color/image_raw/compressed"
DEPTH_TOPIC = "/camera/aligned_depth_to_color/image_raw"
CAMERA_INFO_TOPIC = "/camera/color/camera_info"
SEMANTIC_TOPIC = "/ground_truth/semantic"
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
ODOM_TOPIC = "/odom"

START_NS = 1_750_000_000_000_000_000  # the simulated clock's first TF sample
FIRST_FRAME_OFFSET_NS = 40_000_000
DEPTH_OFFSET_NS = -3_000_000  # depth frames are stamped about 3 ms before colour
LIDAR_OFFSET_NS = 23_000_000  # the LiDAR's revolutions start 23 ms after the frames (no common trigger)
JPEG_FORMAT = "rgb8; jpeg compressed bgr8"  # what image_transport's compressed plugin writes

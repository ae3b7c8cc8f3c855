"""Builders for the standard ROS 2 messages otas-logs writes (rosbags message classes).

Times are integer nanoseconds; arrays are numpy, as rosbags' CDR serialiser expects.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from otas_logs.geometry.camera import CameraIntrinsics
from otas_logs.geometry.transforms import RigidTransform
from otas_logs.ros.typestore import ros2_typestore

__all__ = [
    "camera_info_msg",
    "compressed_image_msg",
    "header_msg",
    "image_msg",
    "odometry_msg",
    "point_cloud_msg",
    "stamp_msg",
    "tf_message_msg",
]

_IMAGE_CHANNELS = {
    "rgb8": (3, np.uint8),
    "mono8": (1, np.uint8),
    "16UC1": (1, np.uint16),
    "32FC1": (1, np.float32),
}


# numpy types to sensor_msgs/PointField datatypes
_POINT_FIELD = {
    np.dtype("i1"): 1, np.dtype("u1"): 2, np.dtype("<i2"): 3, np.dtype("<u2"): 4,
    np.dtype("<i4"): 5, np.dtype("<u4"): 6, np.dtype("<f4"): 7, np.dtype("<f8"): 8,
}  # fmt: skip


def _types() -> Any:
    return ros2_typestore().types


def stamp_msg(stamp_ns: int) -> Any:
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return _types()["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)


def header_msg(stamp_ns: int, frame_id: str) -> Any:
    return _types()["std_msgs/msg/Header"](stamp=stamp_msg(stamp_ns), frame_id=frame_id)


def image_msg(stamp_ns: int, frame_id: str, pixels: np.ndarray, encoding: str) -> Any:
    """A ``sensor_msgs/msg/Image``; ``pixels`` is (H, W) or (H, W, C) matching ``encoding``."""
    channels, dtype = _IMAGE_CHANNELS[encoding]
    data = np.ascontiguousarray(pixels, dtype=np.dtype(dtype).newbyteorder("<"))
    height, width = data.shape[:2]
    if data.size != height * width * channels:
        raise ValueError(f"{encoding} image needs {channels} channel(s), got shape {pixels.shape}")
    return _types()["sensor_msgs/msg/Image"](
        header=header_msg(stamp_ns, frame_id),
        height=height,
        width=width,
        encoding=encoding,
        is_bigendian=0,
        step=width * channels * data.itemsize,
        data=data.view(np.uint8).reshape(-1),
    )


def compressed_image_msg(stamp_ns: int, frame_id: str, data: bytes, fmt: str) -> Any:
    return _types()["sensor_msgs/msg/CompressedImage"](
        header=header_msg(stamp_ns, frame_id), format=fmt, data=np.frombuffer(data, dtype=np.uint8)
    )


def camera_info_msg(stamp_ns: int, frame_id: str, intrinsics: CameraIntrinsics) -> Any:
    t = _types()
    return t["sensor_msgs/msg/CameraInfo"](
        header=header_msg(stamp_ns, frame_id),
        height=intrinsics.height,
        width=intrinsics.width,
        distortion_model=intrinsics.distortion_model,
        d=np.asarray(intrinsics.distortion, dtype=np.float64),
        k=intrinsics.k.reshape(-1),
        r=np.eye(3).reshape(-1),
        p=intrinsics.p.reshape(-1),
        binning_x=0,
        binning_y=0,
        roi=t["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        ),
    )


def _transform_msg(transform: RigidTransform) -> Any:
    t = _types()
    return t["geometry_msgs/msg/Transform"](
        translation=t["geometry_msgs/msg/Vector3"](*transform.translation_m),
        rotation=t["geometry_msgs/msg/Quaternion"](*transform.rotation_xyzw),
    )


def tf_message_msg(transforms: list[tuple[int, str, str, RigidTransform]]) -> Any:
    """A ``tf2_msgs/msg/TFMessage`` from ``(stamp_ns, parent_frame, child_frame, transform)``."""
    t = _types()
    stamped = [
        t["geometry_msgs/msg/TransformStamped"](
            header=header_msg(stamp_ns, parent), child_frame_id=child, transform=_transform_msg(tf)
        )
        for stamp_ns, parent, child, tf in transforms
    ]
    return t["tf2_msgs/msg/TFMessage"](transforms=stamped)


def odometry_msg(
    stamp_ns: int,
    frame_id: str,
    child_frame_id: str,
    *,
    pose: RigidTransform,
    linear_mps: np.ndarray,
    angular_radps: np.ndarray,
    variance: float = 1e-4,
) -> Any:
    """A ``nav_msgs/msg/Odometry``; the twist is in the child frame, as REP 105 says."""
    t = _types()
    covariance = (np.eye(6) * variance).reshape(-1)
    pose_msg = t["geometry_msgs/msg/Pose"](
        position=t["geometry_msgs/msg/Point"](*pose.translation_m),
        orientation=t["geometry_msgs/msg/Quaternion"](*pose.rotation_xyzw),
    )
    twist_msg = t["geometry_msgs/msg/Twist"](
        linear=t["geometry_msgs/msg/Vector3"](*map(float, linear_mps)),
        angular=t["geometry_msgs/msg/Vector3"](*map(float, angular_radps)),
    )
    return t["nav_msgs/msg/Odometry"](
        header=header_msg(stamp_ns, frame_id),
        child_frame_id=child_frame_id,
        pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose_msg, covariance=covariance),
        twist=t["geometry_msgs/msg/TwistWithCovariance"](twist=twist_msg, covariance=covariance.copy()),
    )


def point_cloud_msg(cloud: np.ndarray, stamp_ns: int, frame_id: str) -> Any:
    """A dense PointCloud2 (height 1) of a structured array, one field per column, its offsets kept."""
    names, fields = cloud.dtype.names, cloud.dtype.fields
    if names is None or fields is None:
        raise TypeError(f"point_cloud_msg needs a structured array, not {cloud.dtype}")
    t = _types()
    return t["sensor_msgs/msg/PointCloud2"](
        header=header_msg(stamp_ns, frame_id),
        height=1,
        width=len(cloud),
        fields=[
            t["sensor_msgs/msg/PointField"](
                name=name, offset=fields[name][1], datatype=_POINT_FIELD[fields[name][0]], count=1
            )
            for name in names
        ],
        is_bigendian=False,
        point_step=cloud.dtype.itemsize,
        row_step=cloud.dtype.itemsize * len(cloud),
        data=np.ascontiguousarray(cloud).view(np.uint8).reshape(-1),
        is_dense=True,
    )

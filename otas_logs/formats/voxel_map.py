"""A voxel map as ROS 2 messages and as a PLY file.

- ``/otas/map/cloud``: sensor_msgs/PointCloud2 in the world frame, one point per voxel centre:
  ``x y z`` (float32, m), ``rgb`` (float32 holding 0x00RRGGBB, the PCL/RViz convention),
  ``count`` (uint32), ``<class>_similarity`` (float32, normalised) per class and ``label`` (uint8,
  0 none, i + 1 class i) when prompts were given;
- ``/otas/map/voxels``: otas_msgs/msg/VoxelMap, the voxel vectors ``query`` answers prompts from;
- ``/otas/map/trajectory``: nav_msgs/Path, the keyframes' camera poses.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import IO, Any

import numpy as np

from otas_logs.geometry.transforms import RigidTransform
from otas_logs.ros import messages as msgs
from otas_logs.ros.typestore import ros2_typestore
from otas_logs.stages.voxel_scores import VoxelScores
from otas_logs.stages.voxels import VoxelMap
from otas_logs.writers.mcap_ros2 import QOS_LATCHED, Ros2McapWriter

__all__ = [
    "CLOUD_TOPIC",
    "TRAJECTORY_TOPIC",
    "VOXELS_TOPIC",
    "VOXELS_TYPE",
    "cloud_array",
    "trajectory_msg",
    "voxel_map_msg",
    "write_map_mcap",
    "write_ply",
]

CLOUD_TOPIC = "/otas/map/cloud"
VOXELS_TOPIC = "/otas/map/voxels"
TRAJECTORY_TOPIC = "/otas/map/trajectory"
VOXELS_TYPE = "otas_msgs/msg/VoxelMap"


def cloud_array(voxels: VoxelMap, scores: VoxelScores | None) -> np.ndarray:
    """One structured record per voxel (the PointCloud2 and PLY layouts share it)."""
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<f4"), ("count", "<u4")]
    names = scores.class_names if scores is not None else ()
    fields += [(f"{name}_similarity", "<f4") for name in names]
    if scores is not None:
        fields.append(("label", "u1"))
    out = np.zeros(len(voxels), dtype=np.dtype(fields, align=False))
    points = voxels.points_m.cpu().numpy()
    out["x"], out["y"], out["z"] = points[:, 0], points[:, 1], points[:, 2]
    rgb = voxels.colors_rgb.cpu().numpy().astype(np.uint32)
    out["rgb"] = ((rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]).view(np.float32)
    out["count"] = voxels.counts.cpu().numpy()
    if scores is not None:
        similarity = scores.similarity.cpu().numpy()
        for i, name in enumerate(names):
            out[f"{name}_similarity"] = similarity[i]
        out["label"] = scores.labels.cpu().numpy()
    return out


def _structured(dtype: np.dtype) -> tuple[tuple[str, ...], MappingProxyType[str, tuple[Any, ...]]]:
    """The field names and (dtype, offset) of a structured dtype (every point cloud's)."""
    names, fields = dtype.names, dtype.fields
    assert names is not None and fields is not None, f"not a structured dtype: {dtype}"
    return names, fields


def voxel_map_msg(voxels: VoxelMap, stamp_ns: int, frame_id: str, language_model: str) -> Any:
    t = ros2_typestore().types
    features = voxels.features.float().cpu().numpy()
    return t[VOXELS_TYPE](
        header=msgs.header_msg(stamp_ns, frame_id),
        voxel_size_m=voxels.voxel_size_m,
        voxels=len(voxels),
        embed_dim=features.shape[1],
        centers=voxels.points_m.float().cpu().numpy().reshape(-1),
        features=features.reshape(-1),
        colors=voxels.colors_rgb.cpu().numpy().reshape(-1),
        counts=voxels.counts.cpu().numpy().astype(np.uint32),
        language_model=language_model,
    )


def trajectory_msg(poses: list[tuple[int, np.ndarray]], stamp_ns: int, frame_id: str) -> Any:
    """nav_msgs/Path of ``(stamp_ns, world_from_camera)`` keyframe poses."""
    t = ros2_typestore().types
    stamped = []
    for pose_stamp_ns, world_from_camera in poses:
        tf = RigidTransform.from_matrix(world_from_camera)
        pose = t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](*map(float, tf.translation_m)),
            orientation=t["geometry_msgs/msg/Quaternion"](*map(float, tf.rotation_xyzw)),
        )
        stamped.append(
            t["geometry_msgs/msg/PoseStamped"](header=msgs.header_msg(pose_stamp_ns, frame_id), pose=pose)
        )
    return t["nav_msgs/msg/Path"](header=msgs.header_msg(stamp_ns, frame_id), poses=stamped)


def write_ply(stream: Any, cloud: np.ndarray) -> None:
    """Binary little-endian PLY of the cloud, colour as ``red green blue`` (uchar) for other tools."""
    rgb = cloud["rgb"].view(np.uint32)
    names, dtype_fields = _structured(cloud.dtype)
    fields = [(n, dtype_fields[n][0]) for n in names if n != "rgb"]
    fields[3:3] = [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    out = np.zeros(len(cloud), dtype=np.dtype(fields))
    for name in names:
        if name != "rgb":
            out[name] = cloud[name]
    out["red"], out["green"], out["blue"] = (rgb >> 16) & 255, (rgb >> 8) & 255, rgb & 255
    ply_types = {"<f4": "float", "<u4": "uint", "|u1": "uchar"}
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {len(out)}"]
    out_names, out_fields = _structured(out.dtype)
    header += [f"property {ply_types[out_fields[n][0].str]} {n}" for n in out_names]
    header.append("end_header")
    stream.write(("\n".join(header) + "\n").encode("ascii"))
    stream.write(out.tobytes())


def write_map_mcap(
    stream: IO[bytes],
    voxels: VoxelMap,
    scores: VoxelScores | None,
    *,
    poses: list[tuple[int, np.ndarray]],
    metadata: Mapping[str, Mapping[str, str]],
    language_model: str,
    stamp_ns: int,
    log_time_ns: int,
    world_frame: str,
) -> None:
    """The map MCAP: cloud, voxel vectors and trajectory (latched topics, one message each), and
    the ``metadata`` records (name -> string values)."""
    mcap = Ros2McapWriter(stream)
    mcap.add_topic(CLOUD_TOPIC, "sensor_msgs/msg/PointCloud2", qos=QOS_LATCHED)
    mcap.add_topic(VOXELS_TOPIC, VOXELS_TYPE, qos=QOS_LATCHED)
    mcap.add_topic(TRAJECTORY_TOPIC, "nav_msgs/msg/Path", qos=QOS_LATCHED)
    cloud = msgs.point_cloud_msg(cloud_array(voxels, scores), stamp_ns, world_frame)
    mcap.write(CLOUD_TOPIC, cloud, log_time_ns=log_time_ns)
    mcap.write(
        VOXELS_TOPIC, voxel_map_msg(voxels, stamp_ns, world_frame, language_model), log_time_ns=log_time_ns
    )
    mcap.write(TRAJECTORY_TOPIC, trajectory_msg(poses, stamp_ns, world_frame), log_time_ns=log_time_ns)
    for name, values in metadata.items():
        mcap.add_metadata(name, dict(values))
    mcap.finish()

"""Reading back a ``map`` output: its voxel map, trajectory and provenance (``query``, ``--lidar-map``).

A stored map is input like any other: the records are checked before mcap trusts them, the arrays'
sizes and values before anything is allocated or keyed from them, each problem one line naming the
file and topic.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from otas_logs.errors import InputLogError, InputNotFoundError, shown
from otas_logs.formats.provenance import Provenance, read_provenance
from otas_logs.formats.voxel_map import TRAJECTORY_TOPIC, VOXELS_TOPIC, VOXELS_TYPE
from otas_logs.geometry.transforms import RigidTransform
from otas_logs.ros.typestore import decode_stored
from otas_logs.sources.mcap_checks import mcap_errors
from otas_logs.sources.mcap_chunks import require_summary
from otas_logs.sources.mcap_messages import open_mcap
from otas_logs.stages.voxels import VoxelMap, pack_voxel_keys
from otas_logs.storage.objects import open_bytes
from otas_logs.storage.urls import Location

__all__ = ["StoredMap", "map_provenance", "read_map", "voxel_map_from_msg"]


@dataclass(frozen=True)
class StoredMap:
    voxels: VoxelMap
    language_model: str
    world_frame: str
    stamp_ns: int
    log_time_ns: int
    poses: list[tuple[int, np.ndarray]]
    provenance: Provenance


def map_provenance(path: Location) -> Provenance:
    """The provenance of a ``map`` output; one-line errors for anything else.

    Args:
        path: The map MCAP.

    Returns:
        Its provenance record.

    Raises:
        InputNotFoundError: ``path`` does not exist.
        InputLogError: It is no otas-logs map (no ``/otas/map/voxels`` topic), cannot be read, or
            its provenance record is missing or damaged.
    """
    if isinstance(path, Path) and not path.exists():  # a missing object: the summary's read says so
        raise InputNotFoundError(f"{path}: map not found")
    summary = require_summary(path)
    if VOXELS_TOPIC not in {c.topic for c in summary.channels.values()}:
        raise InputLogError(
            f"{path}: no {VOXELS_TOPIC} topic: not an otas-logs map (make one with `otas-logs map`)"
        )
    return read_provenance(path, summary=summary)


def read_map(path: Location) -> StoredMap:
    """The voxel map and trajectory of a ``map`` output."""
    provenance = map_provenance(path)
    found: dict[str, Any] = {}
    with open_bytes(path) as stream:
        opened = open_mcap(path, stream)  # checks the records before mcap trusts what they declare
        with mcap_errors(path):
            for _, channel, message in opened.reader.iter_messages(topics=[VOXELS_TOPIC, TRAJECTORY_TOPIC]):
                found[channel.topic] = (message, bytes(message.data))
    if VOXELS_TOPIC not in found:
        raise InputLogError(f"{path}: no {VOXELS_TOPIC} message (not an otas-logs map)")
    message, data = found[VOXELS_TOPIC]
    msg: Any = decode_stored(data, VOXELS_TYPE, f"{path}: {VOXELS_TOPIC}")
    poses = []
    if TRAJECTORY_TOPIC in found:
        path_msg: Any = decode_stored(
            found[TRAJECTORY_TOPIC][1], "nav_msgs/msg/Path", f"{path}: {TRAJECTORY_TOPIC}"
        )
        with np.errstate(invalid="ignore", divide="ignore"):  # a zero rotation: NaN, refused below
            poses = [(_stamp(p.header), _pose_matrix(p.pose)) for p in path_msg.poses]
        if not all(np.isfinite(m).all() for _, m in poses):
            raise InputLogError(f"{path}: {TRAJECTORY_TOPIC}: poses that are not finite (or zero rotations)")
    return StoredMap(
        voxels=voxel_map_from_msg(msg, path, _origin(provenance, path)),
        language_model=msg.language_model,
        world_frame=msg.header.frame_id,
        stamp_ns=_stamp(msg.header),
        log_time_ns=message.log_time,
        poses=poses,
        provenance=provenance,
    )


def voxel_map_from_msg(
    msg: Any, source: Location, origin_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
) -> VoxelMap:
    """The map back from a decoded VoxelMap message (keys recomputed from the voxels' points and
    the grid's origin, which the map's provenance records)."""
    where = f"{source}: {VOXELS_TOPIC}"
    v, e = int(msg.voxels), int(msg.embed_dim)
    centers = np.asarray(msg.centers, dtype=np.float32)
    features = np.asarray(msg.features, dtype=np.float32)
    if centers.size != 3 * v or features.size != v * e or len(msg.colors) != 3 * v or len(msg.counts) != v:
        raise InputLogError(f"{where}: array sizes do not match {v} voxels of {e} values")
    size = float(msg.voxel_size_m)
    problem = _map_problem(size, e, centers, features, origin_m)
    if problem is not None:
        raise InputLogError(f"{where}: {problem}")
    points = torch.from_numpy(centers.reshape(v, 3).copy())
    try:
        keys = pack_voxel_keys(points, size, origin_m)
    except ValueError as err:  # beyond the key range: a voxel size tiny for the map's extent
        raise InputLogError(f"{where}: voxel size {size} m: {err}") from err
    return VoxelMap(
        voxel_size_m=size,
        origin_m=origin_m,
        keys=keys,
        points_m=points,
        features=torch.from_numpy(features.reshape(v, e).copy()),
        colors_rgb=torch.from_numpy(np.asarray(msg.colors, dtype=np.uint8).reshape(v, 3).copy()),
        counts=torch.from_numpy(np.asarray(msg.counts, dtype=np.int64)),
    )


def _map_problem(
    size_m: float, embed_dim: int, centers: np.ndarray, features: np.ndarray, origin_m: tuple[float, ...]
) -> str | None:
    """What is wrong with a stored map's values, or None (a stored record is input)."""
    if not (np.isfinite(size_m) and size_m > 0):
        return f"voxel size {size_m} m is not a positive finite size"
    if embed_dim < 1:
        return "embed_dim is 0"
    if not np.isfinite(centers).all():
        return "voxel points that are not finite"
    if not np.isfinite(features).all():
        return "voxel vectors that are not finite"
    if not all(np.isfinite(origin_m)):
        return f"grid origin {list(origin_m)} (its provenance) is not finite"
    return None


def _origin(provenance: Provenance, path: Location) -> tuple[float, float, float]:
    """The grid origin a map's provenance records (older maps: the world origin)."""
    record = provenance.get("map")
    stored = record.get("voxel_origin_m") if isinstance(record, dict) else None
    if stored is None:
        return (0.0, 0.0, 0.0)
    numbers = isinstance(stored, list) and len(stored) == 3
    if not numbers or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in stored):
        raise InputLogError(
            f"{path}: provenance map.voxel_origin_m must be three numbers, got {shown(stored)}"
        )
    return (float(stored[0]), float(stored[1]), float(stored[2]))


def _stamp(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _pose_matrix(pose: Any) -> np.ndarray:
    p, q = pose.position, pose.orientation
    return RigidTransform((p.x, p.y, p.z), (q.x, q.y, q.z, q.w)).matrix()

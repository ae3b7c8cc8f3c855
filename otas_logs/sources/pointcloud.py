"""LiDAR scans: ``sensor_msgs/PointCloud2`` (ROS 1 and ROS 2) and ``foxglove.PointCloud`` to numpy.

The field layout is read from each message's ``fields`` (name, offset, datatype, count), so every
driver's layout decodes the same way: Velodyne (x y z intensity ring time), Ouster (x y z
intensity t reflectivity ring ambient range, organised, zeros where no return), Livox (x y z
intensity tag line timestamp), Hesai (x y z intensity ring timestamp), depth cameras' clouds (x y
z rgb, organised, NaN where no depth). Points without a return (NaN, inf, or exactly the origin,
which Ouster writes for them) are dropped and counted.

Per-point times are read from the first of ``time``, ``t``, ``timestamp``, ``time_stamp``,
``offset_time`` a cloud has, and turned into offsets from the header stamp by their magnitude:
integers are nanoseconds (Ouster ``t``, Livox ``offset_time``), floats seconds (Velodyne ``time``),
and values that can only be absolute are epoch times: above 1e15 nanoseconds (Livox driver2's
float64 ``timestamp``), above 1e8 seconds (Hesai's float64 ``timestamp``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from otas_logs.errors import SchemaError
from otas_logs.geometry.transforms import RigidTransform

__all__ = ["POINT_CLOUD_TYPES", "PointCloud", "decode_point_cloud", "is_point_cloud_type"]

POINT_CLOUD_TYPES = ("sensor_msgs/msg/PointCloud2", "sensor_msgs/PointCloud2", "foxglove.PointCloud")

# sensor_msgs/PointField datatypes
_DATATYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
_TIME_FIELDS = ("time", "t", "timestamp", "time_stamp", "offset_time")
_INTENSITY_FIELDS = ("intensity", "reflectivity", "i")
_MAX_OFFSET_NS = 1_000_000_000  # per-point times further than 1 s from the stamp are not a scan's


@dataclass(frozen=True)
class PointCloud:
    """One scan's points with a return, in the cloud's own frame (``frame_id``), metres."""

    stamp_ns: int
    frame_id: str
    xyz_m: np.ndarray  # (N, 3) float32
    intensity: np.ndarray | None  # (N,) float32, the intensity (or reflectivity) field
    time_offset_ns: np.ndarray | None  # (N,) int64, each point's time minus stamp_ns
    dropped: int  # points without a return
    fields: tuple[str, ...]  # every field the message declared
    time_note: str = ""  # why a time field was not used (empty: used, or none)
    extra: Mapping[str, np.ndarray] = field(default_factory=dict)  # the extra_fields asked for, per point

    def __len__(self) -> int:
        return len(self.xyz_m)


def is_point_cloud_type(type_name: str) -> bool:
    return type_name in POINT_CLOUD_TYPES


def decode_point_cloud(msg: Any, topic: str, extra_fields: tuple[str, ...] = ()) -> PointCloud:
    """The points of a decoded PointCloud2 (or a foxglove.PointCloud given its ROS shape);
    ``extra_fields``: other columns to keep (those the cloud has), for the same points."""
    fields = _fields(msg, topic)
    records = _records(msg, topic, fields)
    names = tuple(fields)
    for axis in "xyz":
        if axis not in fields:
            raise SchemaError(f"{topic}: point cloud has no {axis!r} field (fields: {', '.join(names)})")
    xyz = np.stack([records[a].astype(np.float32) for a in "xyz"], axis=1)
    keep = np.isfinite(xyz).all(axis=1) & (xyz != 0).any(axis=1)  # at the sensor's origin: no return
    pose = getattr(msg, "pose", None)
    if isinstance(pose, RigidTransform):  # foxglove.PointCloud: points in the pose's frame
        xyz = (xyz.astype(np.float64) @ pose.matrix()[:3, :3].T + pose.matrix()[:3, 3]).astype(np.float32)
    intensity = next((records[n] for n in _INTENSITY_FIELDS if n in fields), None)
    stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
    offsets, note = _time_offsets(records, fields, stamp)
    return PointCloud(
        stamp_ns=stamp,
        frame_id=str(msg.header.frame_id),
        xyz_m=np.ascontiguousarray(xyz[keep]),
        intensity=None if intensity is None else intensity[keep].astype(np.float32),
        time_offset_ns=None if offsets is None else offsets[keep],
        dropped=int(len(keep) - keep.sum()),
        fields=names,
        time_note=note,
        extra={n: records[n][keep] for n in extra_fields if n in fields},
    )


def _fields(msg: Any, topic: str) -> dict[str, tuple[int, str, int]]:
    """Field name -> (offset, numpy type, count); unnamed and repeated fields are padding."""
    out: dict[str, tuple[int, str, int]] = {}
    for declared in msg.fields:
        name, datatype, count = str(declared.name), int(declared.datatype), int(declared.count)
        if datatype not in _DATATYPES:
            raise SchemaError(f"{topic}: point field {name!r} has datatype {datatype}, not 1..8")
        if name and name not in out and count >= 1:
            out[name] = (int(declared.offset), _DATATYPES[datatype], count)
    return out


def _records(msg: Any, topic: str, fields: dict[str, tuple[int, str, int]]) -> np.ndarray:
    height, width = int(msg.height), int(msg.width)
    step, row_step = int(msg.point_step), int(msg.row_step)
    order = ">" if bool(msg.is_bigendian) else "<"
    for name, (offset, kind, count) in fields.items():
        if offset < 0 or offset + np.dtype(kind).itemsize * count > step:
            raise SchemaError(
                f"{topic}: point field {name!r} (offset {offset}) does not fit the point step {step}"
            )
    if height * width and row_step < width * step:
        raise SchemaError(f"{topic}: row_step {row_step} is less than width {width} x point_step {step}")
    data = np.frombuffer(bytes(msg.data) if not isinstance(msg.data, np.ndarray) else msg.data, np.uint8)
    if data.size < height * row_step:
        raise SchemaError(
            f"{topic}: point cloud data has {data.size} bytes, {height} rows of {row_step} need "
            f"{height * row_step}"
        )
    dtype = np.dtype(
        {
            "names": list(fields),
            "formats": [
                (order + kind, (count,)) if count > 1 else order + kind for _, kind, count in fields.values()
            ],
            "offsets": [offset for offset, _, _ in fields.values()],
            "itemsize": step,
        }
    )
    rows = data[: height * row_step].reshape(height, row_step)[:, : width * step]
    records = np.ascontiguousarray(rows).reshape(-1).view(dtype)
    return records if all(c == 1 for _, _, c in fields.values()) else _first_elements(records, fields)


def _first_elements(records: np.ndarray, fields: dict[str, tuple[int, str, int]]) -> np.ndarray:
    """Fields with count > 1 (rare) reduced to their first element, so every field is a column."""
    out = np.empty(len(records), dtype=[(n, records.dtype[n].base) for n in fields])
    for name, (_, _, count) in fields.items():
        out[name] = records[name][:, 0] if count > 1 else records[name]
    return out


def _time_offsets(
    records: np.ndarray, fields: dict[str, tuple[int, str, int]], stamp_ns: int
) -> tuple[np.ndarray | None, str]:
    name = next((n for n in _TIME_FIELDS if n in fields), None)
    if name is None or len(records) == 0:
        return None, ""
    integer = fields[name][1][0] in "iu"
    column = records[name]
    values = column.astype(np.float64)
    finite = np.isfinite(values)
    if not finite.any():
        return None, f"per-point field {name!r} holds no finite time"
    largest = float(np.abs(values[finite]).max())
    if integer or largest > 1e15:  # nanoseconds (a float this large is an epoch in ns: Livox)
        if largest > 1e15:
            ns = column.astype(np.int64) if integer else np.round(np.nan_to_num(values)).astype(np.int64)
            offsets = ns - stamp_ns
        else:
            offsets = column.astype(np.int64)
    elif largest > 1e8:  # epoch seconds (Hesai)
        whole = np.floor(np.nan_to_num(values))
        offsets = (whole.astype(np.int64) * 1_000_000_000 - stamp_ns) + np.round(
            (np.nan_to_num(values) - whole) * 1e9
        ).astype(np.int64)
    else:  # seconds from the stamp (Velodyne)
        offsets = np.round(np.nan_to_num(values) * 1e9).astype(np.int64)
    if np.abs(offsets).max() > _MAX_OFFSET_NS:
        return None, f"per-point field {name!r} is more than 1 s from the header stamp: not used"
    return offsets, ""

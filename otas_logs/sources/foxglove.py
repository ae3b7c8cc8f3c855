"""Foxglove's own message schemas, read as the ROS messages they carry the same fields of.

Logs written with the Foxglove SDK (no ROS) hold ``foxglove.RawImage``, ``foxglove.CompressedImage``,
``foxglove.CompressedVideo``, ``foxglove.CameraCalibration``, ``foxglove.FrameTransform(s)`` and
``foxglove.PoseInFrame``, ``foxglove.PointCloud``, in protobuf or JSON; ROS 2 robots that record video write
``foxglove_msgs/msg/CompressedVideo``. Each decoded message is given the shape of its ROS
counterpart (``header.stamp``, ``header.frame_id``, CameraInfo's ``d k r p``, TFMessage's
``transforms``), so everything downstream reads one shape.
"""

from __future__ import annotations

import base64
from collections.abc import Callable
from types import SimpleNamespace
from typing import Any

from otas_logs.geometry.transforms import RigidTransform

__all__ = ["as_ros", "is_static_transforms"]

# foxglove.PackedElementField's numeric types to sensor_msgs/PointField's (both 1..8, other orders)
_FOXGLOVE_FIELD_TYPES = {1: 2, 2: 1, 3: 4, 4: 3, 5: 6, 6: 5, 7: 7, 8: 8}


def _get(msg: Any, name: str, default: Any = None) -> Any:
    if isinstance(msg, dict):
        return msg.get(name, default)
    return getattr(msg, name, default)


def _bytes(value: Any) -> bytes:
    """Bytes from protobuf (bytes) or JSON (base64 text, as Foxglove's JSON schemas encode them)."""
    if isinstance(value, str):
        return base64.b64decode(value)
    return bytes(value or b"")


def _stamp(value: Any) -> SimpleNamespace:
    """A ROS ``Time`` from a protobuf Timestamp (seconds, nanos), a JSON time (sec, nsec) or a ROS one."""
    if value is None:
        return SimpleNamespace(sec=0, nanosec=0)
    for sec, nsec in (("seconds", "nanos"), ("sec", "nsec"), ("sec", "nanosec")):
        if _get(value, sec) is not None and _get(value, nsec) is not None:
            return SimpleNamespace(sec=int(_get(value, sec)), nanosec=int(_get(value, nsec)))
    return SimpleNamespace(sec=0, nanosec=0)


def _header(msg: Any, frame: str = "frame_id") -> SimpleNamespace:
    return SimpleNamespace(stamp=_stamp(_get(msg, "timestamp")), frame_id=str(_get(msg, frame) or ""))


def _xyz(value: Any, *names: str) -> SimpleNamespace:
    return SimpleNamespace(**{n: float(_get(value, n, 0.0) or 0.0) for n in names})


def _raw_image(msg: Any) -> SimpleNamespace:
    return SimpleNamespace(
        header=_header(msg), height=int(_get(msg, "height", 0)), width=int(_get(msg, "width", 0)),
        encoding=str(_get(msg, "encoding", "")), is_bigendian=0, step=int(_get(msg, "step", 0)),
        data=_bytes(_get(msg, "data")),
    )  # fmt: skip


def _compressed(msg: Any) -> SimpleNamespace:
    return SimpleNamespace(
        header=_header(msg), format=str(_get(msg, "format", "")), data=_bytes(_get(msg, "data"))
    )


def _calibration(msg: Any) -> SimpleNamespace:
    k = list(_get(msg, "K", []) or [])
    if len(k) != 9:  # the intrinsics are read from it: said here, with the topic, not later
        raise ValueError(f"CameraCalibration K has {len(k)} values, expected 9")
    return SimpleNamespace(
        header=_header(msg), height=int(_get(msg, "height", 0)), width=int(_get(msg, "width", 0)),
        distortion_model=str(_get(msg, "distortion_model", "")),
        d=list(_get(msg, "D", []) or []), k=list(_get(msg, "K", []) or []),
        r=list(_get(msg, "R", []) or []), p=list(_get(msg, "P", []) or []),
    )  # fmt: skip


def _transform(t: Any) -> SimpleNamespace:
    return SimpleNamespace(
        header=_header(t, "parent_frame_id"),
        child_frame_id=str(_get(t, "child_frame_id", "")),
        transform=SimpleNamespace(
            translation=_xyz(_get(t, "translation"), "x", "y", "z"),
            rotation=_xyz(_get(t, "rotation"), "x", "y", "z", "w"),
        ),
    )


def _transforms(msg: Any) -> SimpleNamespace:
    many = _get(msg, "transforms")
    return SimpleNamespace(transforms=[_transform(t) for t in (many if many is not None else [msg])])


def _pose(msg: Any) -> SimpleNamespace:
    pose = _get(msg, "pose")
    return SimpleNamespace(
        header=_header(msg),
        pose=SimpleNamespace(
            position=_xyz(_get(pose, "position"), "x", "y", "z"),
            orientation=_xyz(_get(pose, "orientation"), "x", "y", "z", "w"),
        ),
    )


def _point_cloud(msg: Any) -> SimpleNamespace:
    """A PointCloud2 shape: one row of ``point_stride`` bytes per point; ``pose`` places the points
    in ``frame_id`` (identity when absent)."""
    data, stride = _bytes(_get(msg, "data")), int(_get(msg, "point_stride", 0) or 0)
    fields = [
        SimpleNamespace(
            name=str(_get(f, "name", "")),
            offset=int(_get(f, "offset", 0) or 0),
            datatype=_FOXGLOVE_FIELD_TYPES.get(_field_type(_get(f, "type", 0)), 0),
            count=1,
        )
        for f in _get(msg, "fields", []) or []
    ]
    pose = _get(msg, "pose")
    position = _xyz(_get(pose, "position"), "x", "y", "z")
    q = _xyz(_get(pose, "orientation"), "x", "y", "z", "w")
    if pose is None or (q.x, q.y, q.z, q.w) == (0.0, 0.0, 0.0, 0.0):
        q.w = 1.0  # an unset orientation is the identity
    return SimpleNamespace(
        header=_header(msg), height=1, width=len(data) // stride if stride > 0 else 0,
        fields=fields, is_bigendian=False, point_step=stride, row_step=len(data), data=data,
        is_dense=False,
        pose=RigidTransform((position.x, position.y, position.z), (q.x, q.y, q.z, q.w)),
    )  # fmt: skip


def _field_type(value: Any) -> int:
    """A protobuf enum arrives as its number, a JSON one as its number or its name."""
    names = {
        "UINT8": 1,
        "INT8": 2,
        "UINT16": 3,
        "INT16": 4,
        "UINT32": 5,
        "INT32": 6,
        "FLOAT32": 7,
        "FLOAT64": 8,
    }
    return names.get(value, 0) if isinstance(value, str) else int(value or 0)


_ADAPTERS: dict[str, Callable[[Any], SimpleNamespace]] = {
    "foxglove.RawImage": _raw_image,
    "foxglove.CompressedImage": _compressed,
    "foxglove.CameraCalibration": _calibration,
    "foxglove.FrameTransform": _transforms,
    "foxglove.FrameTransforms": _transforms,
    "foxglove.PoseInFrame": _pose,
    "foxglove.PointCloud": _point_cloud,
    "foxglove.CompressedVideo": _compressed,
    "foxglove_msgs/msg/CompressedVideo": _compressed,
    "foxglove_msgs/CompressedVideo": _compressed,
}


def as_ros(type_name: str, decode: Callable[[bytes], Any]) -> Callable[[bytes], Any]:
    """``decode``, giving Foxglove messages their ROS shape; other types unchanged."""
    adapter = _ADAPTERS.get(type_name)
    return decode if adapter is None else (lambda raw: adapter(decode(raw)))


def is_static_transforms(topic: str, type_name: str) -> bool:
    """Foxglove transforms carry no static flag: a topic named like ``/tf_static`` holds them."""
    return type_name.startswith("foxglove.Frame") and "static" in topic

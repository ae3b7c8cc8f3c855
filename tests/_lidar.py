"""LiDAR scans laid out the way real drivers publish them, in logs written the way recorders write them.

Each :class:`Layout` is one driver's ``sensor_msgs/PointCloud2`` field layout (names, offsets,
PointField datatypes, point step, organised or not, how it marks a point without a return, what its
per-point time means), with the driver's own topic and frame id. Points are packed into a numpy
structured array with those offsets (what the drivers' C++ structs are in memory) and put in
rosbags' message classes of the right store (Noetic with header ``seq`` for ROS 1, Jazzy for ROS 2).
Whole logs are written with rosbags' writers through ``tests._drivers`` (a ROS 1 ``.bag`` as
``rosbag record`` writes it, a rosbag2 folder with MCAP storage as ``ros2 bag record`` does), with
``/tf_static`` (base_link -> the LiDAR frame) and ``/tf`` (odom -> base_link, moving along x at
:data:`SPEED` m/s). ``foxglove.PointCloud`` logs are written as the Foxglove SDK writes them
(``mcap_protobuf`` with ``foxglove_schemas_protobuf``, or Foxglove's JSON encoding). Nothing here
uses otas_logs' writers.
"""

from __future__ import annotations

import base64
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tests._drivers import _stores, _write

# sensor_msgs/PointField datatypes
INT8, UINT8, INT16, UINT16, INT32, UINT32, FLOAT32, FLOAT64 = range(1, 9)
NUMPY = {INT8: "i1", UINT8: "u1", INT16: "i2", UINT16: "u2", INT32: "i4", UINT32: "u4", FLOAT32: "f4"}
NUMPY[FLOAT64] = "f8"

START_NS = 1_766_000_000 * 10**9 + 250_000_000  # a synchronised robot clock, with nanoseconds
PERIOD_NS = 100_000_000  # 10 Hz scans
SPEED = 2.0  # m/s along odom's x
# base_link -> LiDAR mount: 0.2 m ahead, 0.1 m to the right, 1.5 m up, yawed 90 degrees left
MOUNT_T = (0.2, -0.1, 1.5)
MOUNT_Q = (0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5))

Field = tuple[str, int, int, int]  # name, offset, datatype, count


@dataclass(frozen=True)
class Layout:
    name: str
    topic: str
    frame_id: str
    fields: tuple[Field, ...]
    point_step: int
    time: str | None = None  # "offset_s" "offset_ns" "epoch_ns" "epoch_s": what the time field holds
    organised: bool = False
    missing: str | None = None  # how a point with no return is written: "zeros", "nan"

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(f[0] for f in self.fields)

    @property
    def time_field(self) -> str | None:
        return next((n for n in ("time", "t", "timestamp") if n in self.names), None)


def _xyzi(intensity_offset: int) -> tuple[Field, ...]:
    return (
        ("x", 0, FLOAT32, 1),
        ("y", 4, FLOAT32, 1),
        ("z", 8, FLOAT32, 1),
        ("intensity", intensity_offset, FLOAT32, 1),
    )


LAYOUTS: dict[str, Layout] = {
    # velodyne_pointcloud (ROS 2) PointXYZIRT, packed
    "velodyne-ros2": Layout(
        "velodyne-ros2", "/velodyne_points", "velodyne",
        (*_xyzi(12), ("ring", 16, UINT16, 1), ("time", 18, FLOAT32, 1)), 22, "offset_s",
    ),
    # velodyne_pointcloud (ROS 1): PCL's aligned PointXYZIR + time
    "velodyne-ros1": Layout(
        "velodyne-ros1", "/velodyne_points", "velodyne",
        (*_xyzi(16), ("ring", 20, UINT16, 1), ("time", 24, FLOAT32, 1)), 32, "offset_s",
    ),
    # ouster-ros, legacy point type: organised (rings x columns), zeros where no return
    "ouster": Layout(
        "ouster", "/ouster/points", "os_sensor",
        (*_xyzi(16), ("t", 20, UINT32, 1), ("reflectivity", 24, UINT16, 1), ("ring", 26, UINT16, 1),
         ("ambient", 28, UINT16, 1), ("range", 32, UINT32, 1)),
        48, "offset_ns", organised=True, missing="zeros",
    ),
    # ouster-ros versions with an 8-bit ring
    "ouster-u8-ring": Layout(
        "ouster-u8-ring", "/ouster/points", "os_sensor",
        (*_xyzi(16), ("t", 20, UINT32, 1), ("reflectivity", 24, UINT16, 1), ("ring", 26, UINT8, 1),
         ("ambient", 28, UINT16, 1), ("range", 32, UINT32, 1)),
        48, "offset_ns", organised=True, missing="zeros",
    ),
    # livox_ros_driver2 PointXYZRTLT: absolute epoch nanoseconds as float64
    "livox": Layout(
        "livox", "/livox/lidar", "livox_frame",
        (*_xyzi(12), ("tag", 16, UINT8, 1), ("line", 17, UINT8, 1), ("timestamp", 18, FLOAT64, 1)),
        26, "epoch_ns",
    ),
    # HesaiLidar_ROS_2.0: absolute epoch seconds as float64
    "hesai": Layout(
        "hesai", "/lidar_points", "hesai_lidar",
        (*_xyzi(12), ("ring", 16, UINT16, 1), ("timestamp", 18, FLOAT64, 1)), 26, "epoch_s",
    ),
    # realsense2_camera's organised depth cloud: NaN where there is no depth, colour packed in a float
    "realsense": Layout(
        "realsense", "/camera/depth/color/points", "camera_depth_optical_frame",
        (("x", 0, FLOAT32, 1), ("y", 4, FLOAT32, 1), ("z", 8, FLOAT32, 1), ("rgb", 16, FLOAT32, 1)),
        20, organised=True, missing="nan",
    ),
}  # fmt: skip


def point_dtype(layout: Layout, *, bigendian: bool = False) -> np.dtype:
    """The driver's point struct: its fields at their offsets, ``point_step`` bytes in all."""
    order = ">" if bigendian else "<"
    return np.dtype(
        {
            "names": [f[0] for f in layout.fields],
            "formats": [order + NUMPY[f[2]] for f in layout.fields],
            "offsets": [f[1] for f in layout.fields],
            "itemsize": layout.point_step,
        }
    )


def grid_xyz(n: int) -> np.ndarray:
    """``n`` points with coordinates exact in float32 (sixteenths), none at the origin."""
    k = np.arange(n, dtype=np.float32)
    xyz = np.empty((n, 3), np.float32)
    xyz[:, 0] = np.float32(2.0) + np.float32(0.25) * k
    xyz[:, 1] = np.float32(-1.0) + np.float32(0.125) * k
    xyz[:, 2] = np.float32(0.5) - np.float32(0.0625) * k
    return xyz


def ms_offsets(n: int) -> np.ndarray:
    """Point k taken k milliseconds after the stamp."""
    return np.arange(n, dtype=np.int64) * 1_000_000


def driver_times(layout: Layout, stamp_ns: int, offsets_ns: np.ndarray) -> np.ndarray:
    """What the driver writes in its time field for points ``offsets_ns`` after ``stamp_ns``."""
    offsets = np.asarray(offsets_ns, np.int64)
    if layout.time == "offset_s":
        return (offsets / 1e9).astype(np.float32)
    if layout.time == "offset_ns":
        return offsets.astype(np.uint32)
    if layout.time == "epoch_ns":
        return np.array([float(stamp_ns + int(o)) for o in offsets], np.float64)
    if layout.time == "epoch_s":
        whole, rest = divmod(stamp_ns, 10**9)
        return np.array([whole + (rest + int(o)) / 1e9 for o in offsets], np.float64)
    raise ValueError(f"{layout.name} has no time field")


def point_records(
    layout: Layout,
    xyz: np.ndarray,
    *,
    stamp_ns: int = START_NS,
    offsets_ns: np.ndarray | None = None,
    intensity: np.ndarray | None = None,
    missing: tuple[int, ...] = (),
    width: int | None = None,
    bigendian: bool = False,
) -> np.ndarray:
    """The points as the driver fills its structs (flat, row-major for organised clouds);
    ``missing``: indices of points without a return, written as the driver writes them."""
    n = len(xyz)
    rec = np.zeros(n, point_dtype(layout, bigendian=bigendian))
    rec["x"], rec["y"], rec["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    names = layout.names
    if intensity is None:
        intensity = np.arange(n, dtype=np.float32) * np.float32(4.0)
    if "intensity" in names:
        rec["intensity"] = intensity
    _driver_fields(rec, names, width)
    if layout.time is not None:
        times = np.zeros(n, np.int64) if offsets_ns is None else offsets_ns
        rec[layout.time_field] = driver_times(layout, stamp_ns, times)
    for i in missing:
        if layout.missing == "nan":
            rec["x"][i] = rec["y"][i] = rec["z"][i] = np.nan
        else:  # ouster-ros: a zero point and a zero range
            rec["x"][i] = rec["y"][i] = rec["z"][i] = 0.0
            if "range" in names:
                rec["range"][i] = 0
    return rec


def _driver_fields(rec: np.ndarray, names: tuple[str, ...], width: int | None) -> None:
    """The fields the decoder does not read, filled as the drivers fill them."""
    n = len(rec)
    if "reflectivity" in names:
        rec["reflectivity"] = np.arange(n, dtype=np.uint16) * 3
    if "ring" in names:  # organised: the row is the ring; otherwise 16 rings in turn
        rec["ring"] = np.arange(n) // width if width else np.arange(n) % 16
    if "line" in names:
        rec["line"] = np.arange(n) % 6
        rec["tag"] = 0x10
    if "ambient" in names:
        rec["ambient"] = 100
    if "range" in names:
        rec["range"] = np.arange(n, dtype=np.uint32) * 10 + 2000  # mm
    if "rgb" in names:  # 0x00RRGGBB's bytes read as a float, as PCL packs it
        rec["rgb"] = np.frombuffer(np.full(n, 0x00804020, "<u4").tobytes(), "<f4")


def header(store: Any, stamp_ns: int, frame_id: str, seq: int = 0) -> Any:
    t = store.types
    stamp = t["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
    if "seq" in t["std_msgs/msg/Header"].__dataclass_fields__:  # ROS 1
        return t["std_msgs/msg/Header"](seq=seq, stamp=stamp, frame_id=frame_id)
    return t["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)


def cloud_msg(
    store: Any,
    layout: Layout,
    records: np.ndarray,
    *,
    stamp_ns: int = START_NS,
    height: int = 1,
    row_padding: int = 0,
    bigendian: bool = False,
    fields: tuple[Field, ...] | None = None,
    point_step: int | None = None,
    frame_id: str | None = None,
    seq: int = 0,
) -> Any:
    """A PointCloud2 of ``records`` (``height`` rows); ``row_padding`` bytes (0xff) end each row."""
    t = store.types
    width = len(records) // height
    step = layout.point_step if point_step is None else point_step
    rows = np.frombuffer(records.tobytes(), np.uint8).reshape(height, width * records.dtype.itemsize)
    if row_padding:
        rows = np.concatenate([rows, np.full((height, row_padding), 0xFF, np.uint8)], axis=1)
    point_fields = [
        t["sensor_msgs/msg/PointField"](name=name, offset=offset, datatype=datatype, count=count)
        for name, offset, datatype, count in (layout.fields if fields is None else fields)
    ]
    return t["sensor_msgs/msg/PointCloud2"](
        header=header(store, stamp_ns, layout.frame_id if frame_id is None else frame_id, seq),
        height=height, width=width, fields=point_fields, is_bigendian=bigendian, point_step=step,
        row_step=rows.shape[1], data=np.ascontiguousarray(rows).reshape(-1),
        is_dense=layout.missing is None,
    )  # fmt: skip


def store_for(ros1: bool) -> Any:
    """rosbags' Noetic store (with tf2_msgs) for ROS 1, Jazzy's for ROS 2."""
    return _stores(ros1)


# --- whole logs -------------------------------------------------------------------------------

CLOUD_TYPE, TF_TYPE = "sensor_msgs/msg/PointCloud2", "tf2_msgs/msg/TFMessage"


def _transform(store: Any, stamp_ns: int, parent: str, child: str, *, t: tuple, q: tuple, seq: int) -> Any:
    types = store.types
    transform = types["geometry_msgs/msg/Transform"](
        translation=types["geometry_msgs/msg/Vector3"](x=t[0], y=t[1], z=t[2]),
        rotation=types["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
    )
    return types["geometry_msgs/msg/TransformStamped"](
        header=header(store, stamp_ns, parent, seq), child_frame_id=child, transform=transform
    )


def base_x(stamp_ns: int) -> float:
    """odom -> base_link's x at ``stamp_ns``: SPEED m/s from 0 at START_NS."""
    return SPEED * (stamp_ns - START_NS) / 1e9


def tf_messages(store: Any, lidar_frames: list[str], first_ns: int, last_ns: int) -> list[tuple]:
    """/tf_static (base_link -> each LiDAR frame, latched) and /tf (odom -> base_link every 50 ms,
    from before ``first_ns`` to after ``last_ns``), as (topic, type, log time, message)."""
    out: list[tuple] = []
    static = [_transform(store, first_ns, "base_link", f, t=MOUNT_T, q=MOUNT_Q, seq=0) for f in lidar_frames]
    out.append(("/tf_static", TF_TYPE, first_ns - 200_000_000, store.types[TF_TYPE](transforms=static)))
    step = 50_000_000
    for i, stamp in enumerate(range(first_ns - 2 * step, last_ns + 3 * step, step)):
        edge = _transform(
            store, stamp, "odom", "base_link", t=(base_x(stamp), 0.0, 0.0), q=(0, 0, 0, 1.0), seq=i
        )
        out.append(("/tf", TF_TYPE, stamp + 500_000, store.types[TF_TYPE](transforms=[edge])))
    return out


def write_log(out: Path, *, ros1: bool, clouds: list[tuple[str, int, Any]], tf: bool = True) -> Path:
    """``clouds`` ((topic, log time, PointCloud2) each) with the TF tree around them, written as
    a ROS 1 ``.bag`` or a rosbag2 MCAP folder by rosbags; returns ``out``."""
    store = store_for(ros1)
    messages = [(topic, CLOUD_TYPE, log, msg) for topic, log, msg in clouds]
    if tf:
        frames = sorted({str(m.header.frame_id) for _, _, m in clouds})
        stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, _, m in clouds]
        messages += tf_messages(store, frames, min(stamps), max(stamps) + PERIOD_NS)
    messages.sort(key=lambda m: m[2])
    return _write(out, store, ros1, messages)


def ros2_mcap_file(folder: Path) -> Path:
    """The one ``.mcap`` file of a rosbag2 folder (read as a plain MCAP, with mcap_ros2)."""
    (file,) = folder.glob("*.mcap")
    return file


@dataclass(frozen=True)
class ScanLog:
    path: Path
    layout: Layout
    stamps_ns: list[int]
    xyz: list[np.ndarray]  # per scan, in the LiDAR frame
    offsets_ns: np.ndarray  # every scan's points' times after its stamp


LABELLED_TOPIC = "/ground_truth/points"
LABELLED_FIELDS: tuple[Field, ...] = (
    ("x", 0, FLOAT32, 1),
    ("y", 4, FLOAT32, 1),
    ("z", 8, FLOAT32, 1),
    ("label", 12, UINT32, 1),
)


def write_scan_log(
    out: Path, layout_name: str, *, ros1: bool, scans: int = 3, points: int = 24, labelled: bool = False
) -> ScanLog:
    """A drive: ``scans`` scans of ``layout_name`` at 10 Hz (point k k ms after the stamp), each
    logged 50 ms after its stamp (when the driver has the whole scan), with the TF tree; optionally
    a ground-truth cloud with a ``label`` field beside it."""
    layout = LAYOUTS[layout_name]
    store = store_for(ros1)
    offsets = ms_offsets(points)
    stamps, xyzs, clouds = [], [], []
    for i in range(scans):
        stamp = START_NS + i * PERIOD_NS
        xyz = grid_xyz(points)
        xyz[:, 2] += np.float32(i)  # each scan its own points
        records = point_records(layout, xyz, stamp_ns=stamp, offsets_ns=offsets)
        clouds.append(
            (layout.topic, stamp + 50_000_000, cloud_msg(store, layout, records, stamp_ns=stamp, seq=i))
        )
        if labelled:  # another tool's labels of the same scan
            gt_layout = Layout("ground-truth", LABELLED_TOPIC, layout.frame_id, LABELLED_FIELDS, 16)
            gt = np.zeros(points, point_dtype(gt_layout))
            gt["x"], gt["y"], gt["z"], gt["label"] = xyz[:, 0], xyz[:, 1], xyz[:, 2], 40
            clouds.append(
                (LABELLED_TOPIC, stamp + 60_000_000, cloud_msg(store, gt_layout, gt, stamp_ns=stamp))
            )
        stamps.append(stamp)
        xyzs.append(xyz)
    return ScanLog(write_log(out, ros1=ros1, clouds=clouds), layout, stamps, xyzs, offsets)


def mount_rotate(xyz: np.ndarray) -> np.ndarray:
    """The mount's 90 degree yaw, by hand: (x, y, z) -> (-y, x, z)."""
    xyz = np.asarray(xyz, np.float64)
    return np.stack([-xyz[:, 1], xyz[:, 0], xyz[:, 2]], axis=1)


def world_points(xyz: np.ndarray, stamp_ns: int, offsets_ns: np.ndarray) -> np.ndarray:
    """Where the points are in odom, each placed with the pose at its own time."""
    out = mount_rotate(xyz) + np.asarray(MOUNT_T)
    out[:, 0] += np.array([base_x(stamp_ns + int(o)) for o in offsets_ns])
    return out


def world_from_lidar(stamp_ns: int) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    m[:3, 3] = (MOUNT_T[0] + base_x(stamp_ns), MOUNT_T[1], MOUNT_T[2])
    return m


# --- foxglove.PointCloud (Foxglove SDK) --------------------------------------------------------

# foxglove.PackedElementField.NumericType
FG_UINT8, FG_INT8, FG_UINT16, FG_INT16, FG_UINT32, FG_INT32, FG_FLOAT32, FG_FLOAT64 = range(1, 9)
# x y z float32, intensity uint8, t uint32 (ns after the timestamp) after 3 bytes of padding
FOXGLOVE_FIELDS = (
    ("x", 0, FG_FLOAT32),
    ("y", 4, FG_FLOAT32),
    ("z", 8, FG_FLOAT32),
    ("intensity", 12, FG_UINT8),
    ("t", 16, FG_UINT32),
)
FOXGLOVE_STRIDE = 20
FOXGLOVE_TOPIC, FOXGLOVE_FRAME = "/lidar", "base_link"


def foxglove_data(xyz: np.ndarray, intensity: np.ndarray, offsets_ns: np.ndarray) -> bytes:
    dtype = np.dtype(
        {
            "names": ["x", "y", "z", "intensity", "t"],
            "formats": ["<f4", "<f4", "<f4", "u1", "<u4"],
            "offsets": [0, 4, 8, 12, 16],
            "itemsize": FOXGLOVE_STRIDE,
        }
    )
    rec = np.zeros(len(xyz), dtype)
    rec["x"], rec["y"], rec["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    rec["intensity"], rec["t"] = intensity, offsets_ns
    return rec.tobytes()


def write_foxglove_cloud_log(
    out: Path,
    xyz: np.ndarray,
    intensity: np.ndarray,
    offsets_ns: np.ndarray,
    *,
    pose_t: tuple[float, float, float],
    pose_q: tuple[float, float, float, float],
    stamp_ns: int = START_NS,
    encoding: str = "protobuf",
) -> Path:
    """One foxglove.PointCloud in ``FOXGLOVE_FRAME``, its points placed there by the pose, as the
    Foxglove SDK writes it (protobuf) or in Foxglove's JSON encoding (base64 data, {sec, nsec})."""
    data = foxglove_data(xyz, intensity, offsets_ns)
    log = stamp_ns + 1_000_000
    if encoding == "protobuf":
        from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
        from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
        from foxglove_schemas_protobuf.Pose_pb2 import Pose
        from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
        from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
        from google.protobuf.timestamp_pb2 import Timestamp
        from mcap_protobuf.writer import Writer

        message = PointCloud(
            timestamp=Timestamp(seconds=stamp_ns // 10**9, nanos=stamp_ns % 10**9),
            frame_id=FOXGLOVE_FRAME,
            pose=Pose(
                position=Vector3(x=pose_t[0], y=pose_t[1], z=pose_t[2]),
                orientation=Quaternion(x=pose_q[0], y=pose_q[1], z=pose_q[2], w=pose_q[3]),
            ),
            point_stride=FOXGLOVE_STRIDE,
            fields=[PackedElementField(name=n, offset=o, type=k) for n, o, k in FOXGLOVE_FIELDS],
            data=data,
        )
        with open(out, "wb") as stream:
            writer = Writer(stream)
            writer.write_message(FOXGLOVE_TOPIC, message, log, log)
            writer.finish()
        return out
    from mcap.writer import Writer as McapWriter

    body = {
        "timestamp": {"sec": stamp_ns // 10**9, "nsec": stamp_ns % 10**9},
        "frame_id": FOXGLOVE_FRAME,
        "pose": {
            "position": dict(zip("xyz", pose_t, strict=True)),
            "orientation": dict(zip("xyzw", pose_q, strict=True)),
        },
        "point_stride": FOXGLOVE_STRIDE,
        "fields": [{"name": n, "offset": o, "type": k} for n, o, k in FOXGLOVE_FIELDS],
        "data": base64.b64encode(data).decode(),
    }
    with open(out, "wb") as stream:
        writer = McapWriter(stream)
        writer.start("", "test")
        schema = {"type": "object", "title": "foxglove.PointCloud"}
        sid = writer.register_schema("foxglove.PointCloud", "jsonschema", json.dumps(schema).encode())
        channel = writer.register_channel(FOXGLOVE_TOPIC, "json", sid)
        writer.add_message(channel, log, json.dumps(body).encode(), log)
        writer.finish()
    return out

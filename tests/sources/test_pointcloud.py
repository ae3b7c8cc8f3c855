"""LiDAR scans: every driver's PointCloud2 layout and Foxglove's PointCloud decoded to points with
times, from messages as the drivers build them and from logs as the recorders write them, and
placed in the world (deskewed) by the scan reader."""

from __future__ import annotations

import base64
import json
import math

import numpy as np
import pytest

from otas_logs.errors import InputLogError, SchemaError
from otas_logs.frames.lidar_topics import resolve_lidar_topics
from otas_logs.frames.scans import ScanReader
from otas_logs.sources.foxglove import as_ros
from otas_logs.sources.inspect import inspect_log
from otas_logs.sources.messages import open_message_stream
from otas_logs.sources.pointcloud import decode_point_cloud, is_point_cloud_type
from tests import _lidar as lidar
from tests._lidar import LAYOUTS, START_NS

ROS2 = lidar.store_for(ros1=False)
ROS1 = lidar.store_for(ros1=True)
N = 24


def _expected_offsets(layout: lidar.Layout, stamp_ns: int, offsets_ns: np.ndarray) -> np.ndarray:
    """The offsets the driver's stored times say, worked out from what it stored."""
    stored = lidar.driver_times(layout, stamp_ns, offsets_ns)
    if layout.time == "offset_s":
        return np.round(stored.astype(np.float64) * 1e9).astype(np.int64)
    if layout.time == "epoch_ns":
        return np.array([int(v) - stamp_ns for v in stored], np.int64)
    return stored.astype(np.int64)  # offset_ns; epoch_s is compared with a tolerance


# how far each driver's stored time may be from the point's true time
TIME_TOLERANCE_NS = {"offset_s": 5, "offset_ns": 0, "epoch_ns": 128, "epoch_s": 1000}


def _scan(name: str, *, store=ROS2, stamp_ns: int = START_NS + 123_456_789, missing=(), **kw):
    """(message, xyz, intensity, offsets) of one scan of ``name`` with known values."""
    layout = LAYOUTS[name]
    height = 16 if layout.organised else 1
    n = 32 if layout.organised else N
    xyz = lidar.grid_xyz(n)
    intensity = (np.arange(n, dtype=np.float32) * np.float32(1.5)).astype(np.float32)
    offsets = np.arange(n, dtype=np.int64) * 3_125_037  # not whole microseconds: ~3.1 ms apart
    records = lidar.point_records(
        layout, xyz, stamp_ns=stamp_ns, offsets_ns=offsets, intensity=intensity, missing=missing,
        width=n // height, bigendian=kw.get("bigendian", False),
    )  # fmt: skip
    msg = lidar.cloud_msg(store, layout, records, stamp_ns=stamp_ns, height=height, **kw)
    return msg, xyz, intensity, offsets


# --- each driver's layout ---------------------------------------------------------------------


@pytest.mark.parametrize(
    "name", ["velodyne-ros2", "velodyne-ros1", "ouster", "ouster-u8-ring", "livox", "hesai"]
)
def test_each_lidar_layout_decodes_to_its_points_intensity_and_times(name):
    layout = LAYOUTS[name]
    store = ROS1 if name == "velodyne-ros1" else ROS2
    stamp = START_NS + 123_456_789
    msg, xyz, intensity, offsets = _scan(name, store=store, stamp_ns=stamp)
    cloud = decode_point_cloud(msg, layout.topic)
    assert cloud.stamp_ns == stamp and cloud.frame_id == layout.frame_id
    assert cloud.fields == layout.names
    assert cloud.xyz_m.dtype == np.float32 and cloud.xyz_m.shape == (len(xyz), 3)
    np.testing.assert_array_equal(cloud.xyz_m, xyz)
    np.testing.assert_array_equal(cloud.intensity, intensity)
    assert cloud.dropped == 0 and len(cloud) == len(xyz) and cloud.time_note == ""
    assert cloud.time_offset_ns is not None and cloud.time_offset_ns.dtype == np.int64
    assert np.abs(cloud.time_offset_ns - offsets).max() <= TIME_TOLERANCE_NS[layout.time]
    if layout.time != "epoch_s":
        np.testing.assert_array_equal(cloud.time_offset_ns, _expected_offsets(layout, stamp, offsets))


def test_velodyne_float_seconds_become_nanoseconds_rounded():
    layout = LAYOUTS["velodyne-ros2"]
    stored = np.array([0.0, 1e-3, 0.0999, -0.05], np.float32)  # the driver's float32 seconds
    records = lidar.point_records(layout, lidar.grid_xyz(4))
    records["time"] = stored
    cloud = decode_point_cloud(lidar.cloud_msg(ROS2, layout, records), layout.topic)
    expected = [round(float(s) * 1e9) for s in stored]  # float32 -> float64 exactly, then rounded
    assert cloud.time_offset_ns.tolist() == expected
    assert [
        abs(e - w) <= 5 for e, w in zip(expected, [0, 1_000_000, 99_900_000, -50_000_000], strict=True)
    ] == [True] * 4


def test_ouster_zero_points_are_dropped_and_counted_row_major():
    missing = (0, 5, 17, 31)  # no return: written as x = y = z = 0, range 0
    msg, xyz, intensity, offsets = _scan("ouster", missing=missing)
    assert (msg.height, msg.width, msg.point_step, msg.row_step) == (16, 2, 48, 96)
    cloud = decode_point_cloud(msg, "/ouster/points")
    keep = np.ones(len(xyz), bool)
    keep[list(missing)] = False
    assert cloud.dropped == 4 and len(cloud) == 28
    np.testing.assert_array_equal(cloud.xyz_m, xyz[keep])
    np.testing.assert_array_equal(cloud.intensity, intensity[keep])
    np.testing.assert_array_equal(cloud.time_offset_ns, offsets[keep])


def test_reflectivity_is_the_intensity_when_a_cloud_has_no_intensity():
    ouster = LAYOUTS["ouster"]
    fields = tuple(f for f in ouster.fields if f[0] != "intensity")
    msg, xyz, _, _ = _scan("ouster", fields=fields)
    cloud = decode_point_cloud(msg, "/ouster/points")
    assert "intensity" not in cloud.fields and "reflectivity" in cloud.fields
    assert cloud.intensity.dtype == np.float32
    np.testing.assert_array_equal(cloud.intensity, np.arange(len(xyz), dtype=np.float32) * 3)


def test_a_depth_cameras_organised_cloud_drops_its_nan_points():
    missing = (1, 2, 3, 30)
    msg, xyz, _, _ = _scan("realsense", missing=missing)
    assert msg.is_dense is False and msg.height == 16
    cloud = decode_point_cloud(msg, "/camera/depth/color/points")
    keep = np.ones(len(xyz), bool)
    keep[list(missing)] = False
    assert cloud.fields == ("x", "y", "z", "rgb")
    assert cloud.dropped == 4
    np.testing.assert_array_equal(cloud.xyz_m, xyz[keep])
    assert cloud.intensity is None and cloud.time_offset_ns is None and cloud.time_note == ""


def test_row_padding_after_each_row_is_skipped():
    msg, xyz, _, offsets = _scan("ouster", row_padding=16)
    assert msg.row_step == 2 * 48 + 16
    cloud = decode_point_cloud(msg, "/ouster/points")
    assert cloud.dropped == 0
    np.testing.assert_array_equal(cloud.xyz_m, xyz)
    np.testing.assert_array_equal(cloud.time_offset_ns, offsets)


@pytest.mark.parametrize("name", ["velodyne-ros2", "ouster", "livox"])
def test_a_big_endian_cloud_decodes_like_a_little_endian_one(name):
    big, xyz, intensity, _ = _scan(name, bigendian=True)
    little, _, _, _ = _scan(name)
    assert big.is_bigendian and bytes(big.data) != bytes(little.data)
    a, b = decode_point_cloud(big, "/big"), decode_point_cloud(little, "/little")
    np.testing.assert_array_equal(a.xyz_m, xyz)
    np.testing.assert_array_equal(a.intensity, intensity)
    np.testing.assert_array_equal(a.time_offset_ns, b.time_offset_ns)
    assert a.xyz_m.dtype == np.float32 and a.xyz_m.dtype.isnative


def test_point_cloud_types():
    for name in ("sensor_msgs/msg/PointCloud2", "sensor_msgs/PointCloud2", "foxglove.PointCloud"):
        assert is_point_cloud_type(name)
    assert not is_point_cloud_type("sensor_msgs/msg/LaserScan")
    assert not is_point_cloud_type("sensor_msgs/msg/Image")


# --- per-point times that are not the scan's ---------------------------------------------------


def test_a_time_field_more_than_a_second_from_the_stamp_is_not_used():
    """A Hesai whose header is stamped with the host clock, 2 s behind the sensor's PTP clock."""
    layout = LAYOUTS["hesai"]
    sensor_ns = START_NS + 2_000_000_000
    records = lidar.point_records(
        layout, lidar.grid_xyz(N), stamp_ns=sensor_ns, offsets_ns=lidar.ms_offsets(N)
    )
    cloud = decode_point_cloud(lidar.cloud_msg(ROS2, layout, records, stamp_ns=START_NS), layout.topic)
    assert cloud.time_offset_ns is None
    assert "timestamp" in cloud.time_note and "more than 1 s" in cloud.time_note
    np.testing.assert_array_equal(cloud.xyz_m, lidar.grid_xyz(N))  # the points are still read


def test_relative_seconds_beyond_one_second_are_not_used_either():
    layout = LAYOUTS["velodyne-ros2"]
    records = lidar.point_records(layout, lidar.grid_xyz(4))
    records["time"] = np.array([0.0, 0.5, 1.0, 1.5], np.float32)
    cloud = decode_point_cloud(lidar.cloud_msg(ROS2, layout, records), layout.topic)
    assert cloud.time_offset_ns is None and "'time'" in cloud.time_note


def test_a_time_within_a_second_is_used():
    layout = LAYOUTS["velodyne-ros2"]
    records = lidar.point_records(layout, lidar.grid_xyz(3))
    records["time"] = np.array([-0.999, 0.0, 0.999], np.float32)
    cloud = decode_point_cloud(lidar.cloud_msg(ROS2, layout, records), layout.topic)
    assert cloud.time_note == "" and cloud.time_offset_ns is not None
    assert np.abs(cloud.time_offset_ns - np.array([-999_000_000, 0, 999_000_000])).max() <= 100


# --- malformed clouds: one-line errors naming the topic -----------------------------------------


def _velodyne(**kw):
    layout = LAYOUTS["velodyne-ros2"]
    return lidar.cloud_msg(ROS2, layout, lidar.point_records(layout, lidar.grid_xyz(6)), **kw)


def _raises(msg, topic: str, *words: str) -> str:
    with pytest.raises(SchemaError) as info:
        decode_point_cloud(msg, topic)
    text = str(info.value)
    assert "\n" not in text and topic in text, text
    for word in words:
        assert word in text, text
    return text


def test_a_cloud_without_z_is_refused():
    fields = tuple(f for f in LAYOUTS["velodyne-ros2"].fields if f[0] != "z")
    _raises(_velodyne(fields=fields), "/velodyne_points", "'z'")


def test_a_field_that_does_not_fit_the_point_step_is_refused():
    fields = (*LAYOUTS["velodyne-ros2"].fields[:5], ("time", 20, lidar.FLOAT32, 1))  # 20 + 4 > 22
    _raises(_velodyne(fields=fields), "/velodyne_points", "'time'", "22")


def test_data_shorter_than_its_rows_is_refused():
    msg = _velodyne()
    msg.data = msg.data[:-5]
    _raises(msg, "/velodyne_points", "bytes")


def test_an_organised_cloud_missing_its_last_row_is_refused():
    msg, _, _, _ = _scan("ouster")
    msg.data = msg.data[: 15 * msg.row_step]
    _raises(msg, "/ouster/points", str(15 * 96), str(16 * 96))


def test_an_unknown_datatype_is_refused():
    fields = (*LAYOUTS["velodyne-ros2"].fields[:5], ("time", 18, 9, 1))
    _raises(_velodyne(fields=fields), "/velodyne_points", "'time'", "9")


def test_a_row_step_shorter_than_its_points_is_refused():
    msg = _velodyne()
    msg.row_step = 6 * 22 - 1
    _raises(msg, "/velodyne_points", "row_step")


# --- from logs as the recorders write them -------------------------------------------------------

FILE_CASES = [
    ("velodyne-ros1", "bag"),
    ("velodyne-ros2", "rosbag2"),
    ("velodyne-ros2", "mcap"),
    ("ouster", "bag"),
    ("ouster", "rosbag2"),
    ("livox", "rosbag2"),
    ("livox", "mcap"),
    ("hesai", "bag"),
    ("hesai", "rosbag2"),
    ("realsense", "bag"),
    ("realsense", "mcap"),
]


def _write_one(tmp_path, name: str, container: str, missing=()):
    """Two scans of ``name`` in a recorded log; returns (path, [(msg, xyz, intensity, offsets)])."""
    ros1 = container == "bag"
    store = ROS1 if ros1 else ROS2
    scans = [
        _scan(name, store=store, stamp_ns=START_NS + i * lidar.PERIOD_NS, missing=missing, seq=i)
        for i in range(2)
    ]
    clouds = [
        (LAYOUTS[name].topic, START_NS + i * lidar.PERIOD_NS + 50_000_000, s[0]) for i, s in enumerate(scans)
    ]
    path = lidar.write_log(tmp_path / ("scan.bag" if ros1 else "scan"), ros1=ros1, clouds=clouds)
    return (lidar.ros2_mcap_file(path) if container == "mcap" else path), scans


@pytest.mark.parametrize(("name", "container"), FILE_CASES)
def test_scans_read_back_from_recorded_logs(tmp_path, name, container):
    layout = LAYOUTS[name]
    missing = (3, 9) if layout.missing else ()
    path, scans = _write_one(tmp_path, name, container, missing)
    # decoded while the stream is open (a rosbags reader's types go when it is closed)
    messages = [
        (m, decode_point_cloud(m.decoded(), layout.topic)) for m in open_message_stream(path, [layout.topic])
    ]
    assert [m.topic for m, _ in messages] == [layout.topic] * 2
    assert all(is_point_cloud_type(m.type_name) for m, _ in messages)
    keep = np.ones(len(scans[0][1]), bool)
    keep[list(missing)] = False
    for i, ((_, cloud), (_, xyz, intensity, offsets)) in enumerate(zip(messages, scans, strict=True)):
        stamp = START_NS + i * lidar.PERIOD_NS
        assert cloud.stamp_ns == stamp and cloud.frame_id == layout.frame_id
        assert cloud.fields == layout.names and cloud.dropped == len(missing)
        np.testing.assert_array_equal(cloud.xyz_m, xyz[keep])
        if "intensity" in layout.names:
            np.testing.assert_array_equal(cloud.intensity, intensity[keep])
        if layout.time is None:
            assert cloud.time_offset_ns is None
        else:
            assert np.abs(cloud.time_offset_ns - offsets[keep]).max() <= TIME_TOLERANCE_NS[layout.time]


# --- foxglove.PointCloud -----------------------------------------------------------------------

YAW90 = (0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5))


def _foxglove_points(n: int = 12):
    xyz = lidar.grid_xyz(n)
    intensity = (np.arange(n, dtype=np.uint8) * 21 + 10).astype(np.uint8)  # up to 241: unsigned
    return xyz, intensity, np.arange(n, dtype=np.int64) * 2_000_000


@pytest.mark.parametrize("encoding", ["protobuf", "json"])
def test_a_foxglove_point_cloud_is_placed_in_its_frame_by_its_pose(tmp_path, encoding):
    xyz, intensity, offsets = _foxglove_points()
    stamp = START_NS + 7
    path = lidar.write_foxglove_cloud_log(
        tmp_path / "fox.mcap", xyz, intensity, offsets, pose_t=(1.0, 2.0, 3.0), pose_q=YAW90,
        stamp_ns=stamp, encoding=encoding,
    )  # fmt: skip
    (message,) = open_message_stream(path, [lidar.FOXGLOVE_TOPIC])
    assert message.type_name == "foxglove.PointCloud" and is_point_cloud_type(message.type_name)
    cloud = decode_point_cloud(message.decoded(), lidar.FOXGLOVE_TOPIC)
    assert cloud.stamp_ns == stamp and cloud.frame_id == lidar.FOXGLOVE_FRAME
    assert cloud.fields == ("x", "y", "z", "intensity", "t")
    assert cloud.dropped == 0 and cloud.xyz_m.dtype == np.float32
    expected = lidar.mount_rotate(xyz) + np.array([1.0, 2.0, 3.0])  # yaw 90: (x, y) -> (-y, x)
    np.testing.assert_allclose(cloud.xyz_m, expected, atol=1e-5)
    np.testing.assert_array_equal(cloud.intensity, intensity.astype(np.float32))  # UINT8 stays unsigned
    np.testing.assert_array_equal(cloud.time_offset_ns, offsets)


def test_a_foxglove_point_cloud_without_a_pose_is_in_its_frame(tmp_path):
    xyz, intensity, offsets = _foxglove_points()
    path = lidar.write_foxglove_cloud_log(
        tmp_path / "fox.mcap", xyz, intensity, offsets, pose_t=(0.0, 0.0, 0.0), pose_q=(0.0, 0.0, 0.0, 0.0)
    )
    (message,) = open_message_stream(path, [lidar.FOXGLOVE_TOPIC])
    cloud = decode_point_cloud(message.decoded(), lidar.FOXGLOVE_TOPIC)
    np.testing.assert_array_equal(cloud.xyz_m, xyz)


# each of foxglove's numeric types, a value only that type holds, and its numpy type
FOXGLOVE_TYPES = [
    ("UINT8", 1, 200, "u1"),
    ("INT8", 2, -56, "i1"),
    ("UINT16", 3, 60_000, "<u2"),
    ("INT16", 4, -30_000, "<i2"),
    ("UINT32", 5, 4_000_000_000, "<u4"),
    ("INT32", 6, -2_000_000_000, "<i4"),
    ("FLOAT32", 7, 1.5, "<f4"),
    ("FLOAT64", 8, 2.25, "<f8"),
]


@pytest.mark.parametrize("by_name", [False, True], ids=["number", "name"])
@pytest.mark.parametrize(("type_name", "number", "value", "numpy_type"), FOXGLOVE_TYPES)
def test_each_foxglove_numeric_type_is_read_as_itself(type_name, number, value, numpy_type, by_name):
    """A JSON foxglove.PointCloud (no pose: identity) through the adapter, its intensity of each type."""
    dtype = np.dtype({"names": ["x", "y", "z", "intensity"], "formats": ["<f8", "<f8", "<f8", numpy_type],
                      "offsets": [0, 8, 16, 24], "itemsize": 32})  # fmt: skip
    rec = np.zeros(3, dtype)
    rec["x"], rec["y"], rec["z"], rec["intensity"] = [1.0, 2.0, 3.0], -0.5, 0.25, value
    body = {
        "timestamp": {"sec": 5, "nsec": 6},
        "frame_id": "lidar",
        "point_stride": 32,
        "fields": [
            {"name": n, "offset": o, "type": ("FLOAT64" if by_name else 8)}
            for n, o in (("x", 0), ("y", 8), ("z", 16))
        ]
        + [{"name": "intensity", "offset": 24, "type": type_name if by_name else number}],
        "data": base64.b64encode(rec.tobytes()).decode(),
    }
    msg = as_ros("foxglove.PointCloud", json.loads)(json.dumps(body).encode())
    cloud = decode_point_cloud(msg, "/lidar")
    assert cloud.stamp_ns == 5_000_000_006 and cloud.frame_id == "lidar"
    np.testing.assert_array_equal(
        cloud.xyz_m, np.array([[1.0, -0.5, 0.25], [2.0, -0.5, 0.25], [3.0, -0.5, 0.25]], np.float32)
    )
    np.testing.assert_array_equal(cloud.intensity, np.full(3, value, np.float32))


def test_a_foxglove_field_of_unknown_type_is_refused_naming_the_topic():
    fields = [{"name": n, "offset": 4 * i, "type": 0 if n == "z" else 7} for i, n in enumerate("xyz")]
    body = {
        "frame_id": "lidar",
        "point_stride": 12,
        "fields": fields,
        "data": base64.b64encode(bytes(24)).decode(),
    }
    msg = as_ros("foxglove.PointCloud", json.loads)(json.dumps(body).encode())
    _raises(msg, "/fox/points", "'z'")


def test_a_foxglove_point_moved_onto_the_frames_origin_by_the_pose_is_kept(tmp_path):
    """'No return' is the sensor's origin, before the pose: not where the pose moves a point."""
    xyz, intensity, offsets = _foxglove_points(4)
    xyz[1] = (-1.0, -2.0, -3.0)  # a return 3.7 m from the sensor, at frame_id's origin after the pose
    path = lidar.write_foxglove_cloud_log(
        tmp_path / "fox.mcap", xyz, intensity, offsets, pose_t=(1.0, 2.0, 3.0), pose_q=(0.0, 0.0, 0.0, 1.0)
    )
    (message,) = open_message_stream(path, [lidar.FOXGLOVE_TOPIC])
    cloud = decode_point_cloud(message.decoded(), lidar.FOXGLOVE_TOPIC)
    assert cloud.dropped == 0 and len(cloud) == 4


# --- scans in the world --------------------------------------------------------------------------


@pytest.mark.parametrize(("name", "ros1"), [("velodyne-ros1", True), ("velodyne-ros2", False)])
def test_scans_are_deskewed_into_the_world_with_the_tf(tmp_path, name, ros1):
    log = lidar.write_scan_log(tmp_path / ("drive.bag" if ros1 else "drive"), name, ros1=ros1)
    reader = ScanReader(log.path, [log.layout.topic])
    scans = list(reader)
    assert [s.index for s in scans] == [0, 1, 2]
    assert [s.stamp_ns for s in scans] == log.stamps_ns
    assert reader.report.scans[log.layout.topic] == 3 and not reader.report.skipped
    for scan, xyz, stamp in zip(scans, log.xyz, log.stamps_ns, strict=True):
        assert scan.world_frame == "odom" and scan.deskewed and scan.cloud.frame_id == "velodyne"
        np.testing.assert_allclose(scan.world_from_lidar, lidar.world_from_lidar(stamp), atol=1e-9)
        expected = lidar.world_points(xyz, stamp, log.offsets_ns)
        np.testing.assert_allclose(scan.points_world_m, expected, atol=1e-3)
        # the robot drove 2 mm per millisecond: the points of the scan are not all at the stamp's pose
        at_stamp = lidar.world_points(xyz, stamp, np.zeros_like(log.offsets_ns))
        assert np.abs(scan.points_world_m[:, 0] - at_stamp[:, 0]).max() > 0.04


@pytest.mark.parametrize("ros1", [True, False])
def test_the_lidar_topics_are_the_scans_not_a_cloud_with_labels(tmp_path, ros1):
    log = lidar.write_scan_log(
        tmp_path / ("drive.bag" if ros1 else "drive"), "velodyne-ros2", ros1=ros1, labelled=True
    )
    summary = inspect_log(log.path)
    assert {lidar.LABELLED_TOPIC, "/velodyne_points"} <= {t.topic for t in summary.topics}
    chosen = resolve_lidar_topics(log.path, summary.topics, None)
    assert chosen.topics == ("/velodyne_points",)
    assert len(chosen.warnings) == 1 and lidar.LABELLED_TOPIC in chosen.warnings[0]
    assert "'label'" in chosen.warnings[0]


def test_a_scan_whose_time_is_from_another_clock_is_placed_at_its_stamp(tmp_path):
    layout = LAYOUTS["hesai"]
    sensor_ns = START_NS + 3_000_000_000
    records = lidar.point_records(
        layout, lidar.grid_xyz(N), stamp_ns=sensor_ns, offsets_ns=lidar.ms_offsets(N)
    )
    msg = lidar.cloud_msg(ROS2, layout, records, stamp_ns=START_NS)
    path = lidar.write_log(
        tmp_path / "drive", ros1=False, clouds=[(layout.topic, START_NS + 50_000_000, msg)]
    )
    reader = ScanReader(path, [layout.topic])
    (scan,) = list(reader)
    assert not scan.deskewed
    expected = lidar.world_points(lidar.grid_xyz(N), START_NS, np.zeros(N, np.int64))
    np.testing.assert_allclose(scan.points_world_m, expected, atol=1e-6)
    assert any("more than 1 s" in note for note in reader.report.notes)


def test_a_malformed_scan_in_a_log_is_an_input_error_naming_the_topic(tmp_path):
    layout = LAYOUTS["velodyne-ros2"]
    fields = tuple(f for f in layout.fields if f[0] != "z")
    msg = lidar.cloud_msg(ROS2, layout, lidar.point_records(layout, lidar.grid_xyz(6)), fields=fields)
    path = lidar.write_log(tmp_path / "drive", ros1=False, clouds=[(layout.topic, START_NS + 1, msg)])
    with pytest.raises(InputLogError, match="/velodyne_points"):
        list(ScanReader(path, [layout.topic]))

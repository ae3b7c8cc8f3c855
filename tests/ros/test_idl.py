"""``ros2idl`` schemas (ROS 2 Jazzy's rosbag2 for IDL-defined types) decode like ``ros2msg``."""

from __future__ import annotations

import numpy as np
import pytest

from otas_logs.errors import SchemaError
from otas_logs.frames import FrameReader
from otas_logs.ros.idl import ros2idl_store_from_schema
from tests._drivers import write_driver_log
from tests._idl import idl_schema, with_idl_schemas


def test_frames_from_ros2idl_schemas_equal_those_from_ros2msg(tmp_path):
    bag = write_driver_log(tmp_path / "oak", "oakd", ros1=False)
    msg = next(bag.glob("*.mcap"))
    idl = with_idl_schemas(msg, tmp_path / "idl.mcap")
    reference, frames = list(FrameReader(msg)), list(FrameReader(idl))
    assert len(frames) == len(reference) == 5
    for a, b in zip(reference, frames, strict=True):
        assert a.stamp_ns == b.stamp_ns
        np.testing.assert_array_equal(a.rgb, b.rgb)
        np.testing.assert_array_equal(a.depth_m, b.depth_m)
        np.testing.assert_array_equal(a.world_from_camera, b.world_from_camera)
        assert a.intrinsics == b.intrinsics


def test_a_ros2idl_schema_that_does_not_parse_or_lacks_its_type_is_one_line():
    with pytest.raises(SchemaError, match=r"ros2idl schema 'sensor_msgs/msg/Image' does not parse"):
        ros2idl_store_from_schema("sensor_msgs/msg/Image", "module sensor_msgs { struct {")
    with pytest.raises(SchemaError, match=r"does not define 'sensor_msgs/msg/Image'"):
        ros2idl_store_from_schema("sensor_msgs/msg/Image", idl_schema("std_msgs/msg/Header"))

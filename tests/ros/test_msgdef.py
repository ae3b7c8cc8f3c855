from __future__ import annotations

import re

import pytest
from mcap_ros2._dynamic import generate_dynamic
from rosbags.typesys import get_types_from_msg

from otas_logs.errors import SchemaError
from otas_logs.ros.msgdef import SEPARATOR, rosbag2_message_definition, split_message_definition

TYPES = [
    "sensor_msgs/msg/Image",
    "sensor_msgs/msg/CompressedImage",
    "sensor_msgs/msg/CameraInfo",
    "tf2_msgs/msg/TFMessage",
    "nav_msgs/msg/Odometry",
    "sensor_msgs/msg/PointCloud2",
]


def _blocks(text: str) -> list[str]:
    return re.findall(r"^MSG: (\S+)$", text, re.MULTILINE)


def test_dependency_order_is_rosbag2s():
    # the order rosbag2 writes (depth first, sorted dependencies), as seen in real recordings
    assert _blocks(rosbag2_message_definition("tf2_msgs/msg/TFMessage")) == [
        "geometry_msgs/TransformStamped",
        "geometry_msgs/Transform",
        "geometry_msgs/Quaternion",
        "geometry_msgs/Vector3",
        "std_msgs/Header",
        "builtin_interfaces/Time",
    ]
    assert _blocks(rosbag2_message_definition("nav_msgs/msg/Odometry")) == [
        "geometry_msgs/PoseWithCovariance",
        "geometry_msgs/Pose",
        "geometry_msgs/Point",
        "geometry_msgs/Quaternion",
        "geometry_msgs/TwistWithCovariance",
        "geometry_msgs/Twist",
        "geometry_msgs/Vector3",
        "std_msgs/Header",
        "builtin_interfaces/Time",
    ]


@pytest.mark.parametrize("type_name", TYPES)
def test_definitions_parse_in_both_ros_stacks(type_name):
    text = rosbag2_message_definition(type_name)
    assert text.count(SEPARATOR) == len(_blocks(text))
    assert len(set(_blocks(text))) == len(_blocks(text)), "each dependency once"
    decoders = generate_dynamic(type_name, text)
    assert type_name in decoders
    root, deps = split_message_definition(text)
    parsed = get_types_from_msg(root, type_name)
    assert type_name in parsed
    for dep, body in deps.items():
        pkg, name = dep.split("/")
        assert f"{pkg}/msg/{name}" in get_types_from_msg(body, f"{pkg}/msg/{name}")


def test_unknown_type_is_a_schema_error():
    with pytest.raises(SchemaError, match="no_such_msgs/msg/Thing"):
        rosbag2_message_definition("no_such_msgs/msg/Thing")

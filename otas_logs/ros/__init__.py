"""ROS message plumbing: the type store, rosbag2-style definitions and message builders."""

from __future__ import annotations

from otas_logs.ros.msgdef import rosbag2_message_definition as rosbag2_message_definition
from otas_logs.ros.typestore import normalize_type_name as normalize_type_name
from otas_logs.ros.typestore import ros2_typestore as ros2_typestore

__all__ = ["normalize_type_name", "ros2_typestore", "rosbag2_message_definition"]

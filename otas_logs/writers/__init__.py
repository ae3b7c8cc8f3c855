"""The containers every output is written in: atomically renamed files and ROS 2 MCAP logs."""

from __future__ import annotations

from otas_logs.writers.atomic import atomic_output as atomic_output
from otas_logs.writers.mcap_ros2 import Ros2McapWriter as Ros2McapWriter

__all__ = ["Ros2McapWriter", "atomic_output"]

"""The rosbags type store used to build, serialise and describe ROS 2 messages."""

from __future__ import annotations

from functools import lru_cache
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

__all__ = ["normalize_type_name", "ros2_typestore"]


@lru_cache(maxsize=1)
def ros2_typestore() -> Typestore:
    """ROS 2 Humble message types (built once, on first use)."""
    from rosbags.typesys import Stores, get_typestore  # noqa: PLC0415 - keeps CLI start-up light

    return get_typestore(Stores.ROS2_HUMBLE)


def normalize_type_name(name: str) -> str:
    """``sensor_msgs/msg/Image`` and ``sensor_msgs/Image`` both become ``sensor_msgs/Image``."""
    parts = name.split("/")
    if len(parts) == 3 and parts[1] in ("msg", "srv", "action"):
        return f"{parts[0]}/{parts[2]}"
    return name

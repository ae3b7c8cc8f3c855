"""The rosbags type store used to build, serialise and describe ROS 2 messages."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

__all__ = ["normalize_type_name", "ros2_typestore", "schemas_dir"]


def schemas_dir() -> Path:
    """The ``schemas/`` folder of this checkout: the message definitions otas-logs writes."""
    return Path(__file__).resolve().parents[2] / "schemas"


@lru_cache(maxsize=1)
def ros2_typestore() -> Typestore:
    """ROS 2 Humble message types plus those in ``schemas/`` (built once, on first use)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # noqa: PLC0415 - light CLI start

    store = get_typestore(Stores.ROS2_HUMBLE)
    types: dict = {}
    for path in sorted(schemas_dir().glob("*/msg/*.msg")):
        name = f"{path.parent.parent.name}/msg/{path.stem}"
        types.update(get_types_from_msg(path.read_text(encoding="utf-8"), name))
    store.register(types)
    return store


def normalize_type_name(name: str) -> str:
    """``sensor_msgs/msg/Image`` and ``sensor_msgs/Image`` both become ``sensor_msgs/Image``."""
    parts = name.split("/")
    if len(parts) == 3 and parts[1] in ("msg", "srv", "action"):
        return f"{parts[0]}/{parts[2]}"
    return name

"""The rosbags type store used to build, serialise and describe ROS 2 messages."""

from __future__ import annotations

from functools import lru_cache
from importlib import resources
from typing import TYPE_CHECKING, Any

from otas_logs.errors import InputLogError, one_line

if TYPE_CHECKING:
    from importlib.resources.abc import Traversable

    from rosbags.typesys.store import Typestore

__all__ = [
    "ROS_EQUIVALENT",
    "VIDEO_TYPE",
    "decode_stored",
    "message_definitions",
    "normalize_type_name",
    "ros2_typestore",
    "schemas_dir",
]

VIDEO_TYPE = "foxglove_msgs/CompressedVideo"
# the Foxglove schemas read as ROS messages (sources/foxglove.py), and the ROS type each is read as
ROS_EQUIVALENT = {
    "foxglove.RawImage": "sensor_msgs/Image",
    "foxglove.CompressedImage": "sensor_msgs/CompressedImage",
    "foxglove.CameraCalibration": "sensor_msgs/CameraInfo",
    "foxglove.FrameTransform": "tf2_msgs/TFMessage",
    "foxglove.FrameTransforms": "tf2_msgs/TFMessage",
    "foxglove.PoseInFrame": "geometry_msgs/PoseStamped",
    "foxglove.CompressedVideo": VIDEO_TYPE,
    "foxglove.PointCloud": "sensor_msgs/PointCloud2",
}


def schemas_dir() -> Traversable:
    """The message definitions otas-logs writes: ``schemas/`` of the checkout, shipped in the wheel
    as ``otas_logs.schemas``."""
    return resources.files("otas_logs.schemas")


def message_definitions() -> dict[str, str]:
    """``{"pkg/msg/Type": text}`` of every ``<pkg>/msg/<Type>.msg`` in :func:`schemas_dir`."""
    found = {}
    for package in schemas_dir().iterdir():
        folder = package / "msg"
        if package.is_dir() and folder.is_dir():
            for path in folder.iterdir():
                if path.name.endswith(".msg"):
                    found[f"{package.name}/msg/{path.name.removesuffix('.msg')}"] = path.read_text(
                        encoding="utf-8"
                    )
    return dict(sorted(found.items()))


@lru_cache(maxsize=1)
def ros2_typestore() -> Typestore:
    """ROS 2 Humble message types plus those in ``schemas/`` (built once, on first use)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # noqa: PLC0415 - light CLI start

    store = get_typestore(Stores.ROS2_HUMBLE)
    types: dict = {}
    for name, text in message_definitions().items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


def decode_stored(data: bytes, kind: str, where: str) -> Any:
    """A CDR message of ``kind`` read back from a file; what does not decode is one
    :class:`InputLogError` starting with ``where`` (the file and topic)."""
    try:
        return ros2_typestore().deserialize_cdr(data, kind)  # rosbags: the store's own class
    except Exception as err:  # rosbags raises SerdeError, struct.error, IndexError, ...
        raise InputLogError(
            f"{where}: not a {kind} message ({type(err).__name__}: {one_line(err)[:200]})"
        ) from err


def normalize_type_name(name: str) -> str:
    """Normalize a message type name to ``pkg/Type``.

    ``sensor_msgs/msg/Image`` and ``sensor_msgs/Image`` both become ``sensor_msgs/Image``; a
    Foxglove schema becomes the ROS type it is read as (``foxglove.RawImage``: ``sensor_msgs/Image``).

    Args:
        name: A ROS type name (``pkg/Type``, or with ``msg``, ``srv`` or ``action``) or a Foxglove schema.

    Returns:
        The name without its middle part, or the Foxglove schema's ROS type; other names unchanged.
    """
    if name in ROS_EQUIVALENT:
        return ROS_EQUIVALENT[name]
    parts = name.split("/")
    if len(parts) == 3 and parts[1] in ("msg", "srv", "action"):
        return f"{parts[0]}/{parts[2]}"
    return name

"""Logs laid out the way real camera drivers publish and real recorders write them.

Each layout uses the driver's own topic names, encodings and frame ids (RealSense in its ROS 1
and ROS 2 namespaces, ZED, OAK-D, Azure Kinect, an openni-style ``image_rect_color`` +
``depth_registered`` camera, a two-camera rig), and is written with rosbags' own writers: a
ROS 1 ``.bag`` (Noetic definitions, headers with ``seq``) or a rosbag2 folder with MCAP storage,
as ``rosbag record`` and ``ros2 bag record`` write them. Nothing here uses otas_logs' writers.

Colour pixels say which stream they came from (a stream's index in its red channel), depth is
a constant per stream (in the stream's own unit), so a test can tell which streams were read.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tests._ros1 import noetic_store

W, H = 32, 24
RATE_HZ = 10
START_NS = 1_766_000_000 * 10**9  # December 2025: a robot whose clock is synchronised


@dataclass(frozen=True)
class Stream:
    topic: str
    encoding: str  # an Image encoding; "info" for a CameraInfo topic
    frame_id: str
    value: float = 0.0  # depth in metres (written in the encoding's unit); colour: the red value


def _cam(ns: str, frame_prefix: str, *, aligned: str = "aligned_depth_to_color") -> list[Stream]:
    """A RealSense (realsense2_camera) under ``ns``: colour, depth, aligned depth, infra1."""
    color, depth = f"{frame_prefix}_color_optical_frame", f"{frame_prefix}_depth_optical_frame"
    return [
        Stream(f"{ns}/color/image_raw", "rgb8", color, 10),
        Stream(f"{ns}/color/camera_info", "info", color),
        Stream(f"{ns}/depth/image_rect_raw", "16UC1", depth, 3.0),
        Stream(f"{ns}/depth/camera_info", "info", depth),
        Stream(f"{ns}/{aligned}/image_raw", "16UC1", color, 2.0),
        Stream(f"{ns}/{aligned}/camera_info", "info", color),
        Stream(f"{ns}/infra1/image_rect_raw", "mono8", f"{frame_prefix}_infra1_optical_frame"),
        Stream(f"{ns}/infra1/camera_info", "info", f"{frame_prefix}_infra1_optical_frame"),
    ]


_ZED_LEFT, _ZED_RIGHT = "zed_left_camera_frame_optical", "zed_right_camera_frame_optical"
_KINECT_RGB, _KINECT_DEPTH = "rgb_camera_link", "depth_camera_link"

LAYOUTS: dict[str, list[Stream]] = {
    "realsense-ros1": _cam("/camera", "camera"),
    "realsense-ros2": _cam("/camera/camera", "camera"),
    "zed": [
        Stream("/zed/zed_node/rgb/image_rect_color", "bgra8", _ZED_LEFT, 10),
        Stream("/zed/zed_node/rgb/camera_info", "info", _ZED_LEFT),
        Stream("/zed/zed_node/left/image_rect_color", "bgra8", _ZED_LEFT, 20),
        Stream("/zed/zed_node/left/camera_info", "info", _ZED_LEFT),
        Stream("/zed/zed_node/right/image_rect_color", "bgra8", _ZED_RIGHT, 30),
        Stream("/zed/zed_node/right/camera_info", "info", _ZED_RIGHT),
        Stream("/zed/zed_node/depth/depth_registered", "32FC1", _ZED_LEFT, 2.0),
        Stream("/zed/zed_node/depth/camera_info", "info", _ZED_LEFT),
        Stream("/zed/zed_node/confidence/confidence_map", "32FC1", _ZED_LEFT, 50.0),
    ],
    "oakd": [
        Stream("/oak/rgb/image_raw", "bgr8", "oak_rgb_camera_optical_frame", 10),
        Stream("/oak/rgb/camera_info", "info", "oak_rgb_camera_optical_frame"),
        Stream("/oak/stereo/image_raw", "16UC1", "oak_rgb_camera_optical_frame", 2.0),
        Stream("/oak/stereo/camera_info", "info", "oak_rgb_camera_optical_frame"),
    ],
    "kinect": [
        Stream("/rgb/image_raw", "bgra8", _KINECT_RGB, 10),
        Stream("/rgb/camera_info", "info", _KINECT_RGB),
        Stream("/depth/image_raw", "16UC1", _KINECT_DEPTH, 3.0),
        Stream("/depth/camera_info", "info", _KINECT_DEPTH),
        Stream("/depth_to_rgb/image_raw", "16UC1", _KINECT_RGB, 2.0),
        Stream("/depth_to_rgb/camera_info", "info", _KINECT_RGB),
        Stream("/ir/image_raw", "mono16", _KINECT_DEPTH, 1.0),
        Stream("/ir/camera_info", "info", _KINECT_DEPTH),
    ],
    "openni": [
        Stream("/camera/rgb/image_raw", "bgr8", "camera_rgb_optical_frame", 20),
        Stream("/camera/rgb/image_rect_color", "bgr8", "camera_rgb_optical_frame", 10),
        Stream("/camera/rgb/camera_info", "info", "camera_rgb_optical_frame"),
        Stream("/camera/depth/image_raw", "16UC1", "camera_depth_optical_frame", 3.0),
        Stream("/camera/depth/camera_info", "info", "camera_depth_optical_frame"),
        Stream("/camera/depth_registered/image_raw", "32FC1", "camera_rgb_optical_frame", 2.0),
        Stream("/camera/depth_registered/camera_info", "info", "camera_rgb_optical_frame"),
    ],
    "rig": _cam("/robot/cam_front", "cam_front") + _cam("/robot/cam_left", "cam_left"),
}

# what the reader should pick by default: (colour, depth, camera info); None: it must refuse
EXPECTED: dict[str, tuple[str, str, str] | None] = {
    "realsense-ros1": (
        "/camera/color/image_raw",
        "/camera/aligned_depth_to_color/image_raw",
        "/camera/color/camera_info",
    ),
    "realsense-ros2": (
        "/camera/camera/color/image_raw",
        "/camera/camera/aligned_depth_to_color/image_raw",
        "/camera/camera/color/camera_info",
    ),
    "zed": (
        "/zed/zed_node/rgb/image_rect_color",
        "/zed/zed_node/depth/depth_registered",
        "/zed/zed_node/rgb/camera_info",
    ),
    "oakd": ("/oak/rgb/image_raw", "/oak/stereo/image_raw", "/oak/rgb/camera_info"),
    "kinect": ("/rgb/image_raw", "/depth_to_rgb/image_raw", "/rgb/camera_info"),
    "openni": (
        "/camera/rgb/image_rect_color",
        "/camera/depth_registered/image_raw",
        "/camera/rgb/camera_info",
    ),
    "rig": None,  # two cameras with depth: the user picks one
}
ROS1_LAYOUTS = {"realsense-ros1", "kinect", "openni"}  # the others are ROS 2 drivers


def _stores(ros1: bool) -> Any:
    if ros1:
        return noetic_store()
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


class _Messages:
    def __init__(self, store: Any, ros1: bool) -> None:
        self.t, self.ros1 = store.types, ros1
        self.seq = 0

    def header(self, stamp_ns: int, frame_id: str) -> Any:
        stamp = self.t["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
        if self.ros1:
            self.seq += 1
            return self.t["std_msgs/msg/Header"](seq=self.seq, stamp=stamp, frame_id=frame_id)
        return self.t["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id)

    def image(self, stamp_ns: int, s: Stream) -> Any:
        if s.encoding == "16UC1":
            pixels = np.full((H, W), round(s.value * 1000), "<u2")
        elif s.encoding == "mono16":
            pixels = np.full((H, W), round(s.value * 1000), "<u2")
        elif s.encoding == "32FC1":
            pixels = np.full((H, W), s.value, "<f4")
        elif s.encoding == "mono8":
            pixels = np.full((H, W), 7, np.uint8)
        else:
            channels = 4 if s.encoding.endswith("a8") else 3
            pixels = np.zeros((H, W, channels), np.uint8)
            pixels[..., 0 if s.encoding.startswith("rgb") else 2] = int(s.value)
        data = np.frombuffer(pixels.tobytes(), np.uint8)
        return self.t["sensor_msgs/msg/Image"](
            header=self.header(stamp_ns, s.frame_id), height=H, width=W, encoding=s.encoding,
            is_bigendian=0, step=len(data) // H, data=data,
        )  # fmt: skip

    def info(self, stamp_ns: int, s: Stream) -> Any:
        k = np.array([30.0, 0, (W - 1) / 2, 0, 30.0, (H - 1) / 2, 0, 0, 1])
        p = np.array([30.0, 0, (W - 1) / 2, 0, 0, 30.0, (H - 1) / 2, 0, 0, 0, 1, 0])
        r = np.eye(3).ravel()
        fields = (
            {"D": np.zeros(5), "K": k, "R": r, "P": p}
            if self.ros1
            else {"d": np.zeros(5), "k": k, "r": r, "p": p}
        )
        roi = self.t["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        )
        return self.t["sensor_msgs/msg/CameraInfo"](
            header=self.header(stamp_ns, s.frame_id), height=H, width=W, distortion_model="plumb_bob",
            binning_x=0, binning_y=0, roi=roi, **fields,
        )  # fmt: skip

    def tf(self, stamp_ns: int, pairs: list[tuple[str, str, float]]) -> Any:
        transforms = []
        for parent, child, x in pairs:
            transform = self.t["geometry_msgs/msg/Transform"](
                translation=self.t["geometry_msgs/msg/Vector3"](x=x, y=0.0, z=0.0),
                rotation=self.t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            )
            transforms.append(
                self.t["geometry_msgs/msg/TransformStamped"](
                    header=self.header(stamp_ns, parent), child_frame_id=child, transform=transform
                )
            )
        return self.t["tf2_msgs/msg/TFMessage"](transforms=transforms)


def write_driver_log(
    out: Path,
    layout: str,
    *,
    frames: int = 5,
    ros1: bool | None = None,
    start_ns: int = START_NS,
    camera_ns: Callable[[int], int] | None = None,
    tf_ns: Callable[[int], int] | None = None,
    log_ns: Callable[[int], int] | None = None,
    no_tf_for: tuple[str, ...] = (),
) -> Path:
    """``layout``'s streams, ``frames`` stamps at 10 Hz, with /tf (odom -> base_link) and
    /tf_static (base_link -> every optical frame); returns the bag (a file or a folder).

    ``camera_ns(i)``, ``tf_ns(i)`` and ``log_ns(i)`` give the i-th sample's header stamps (the
    camera's, the TF publisher's) and log time; by default all ``start_ns + i / 10 Hz``, each
    message logged a little after its stamp. ``no_tf_for``: optical frames left out of the TF."""
    streams = LAYOUTS[layout]
    ros1 = layout in ROS1_LAYOUTS if ros1 is None else ros1
    store = _stores(ros1)
    m = _Messages(store, ros1)
    period = 10**9 // RATE_HZ
    default = lambda i: start_ns + i * period  # noqa: E731
    camera_ns, tf_ns, log_ns = camera_ns or default, tf_ns or default, log_ns or default
    frames_ids = sorted({s.frame_id for s in streams if s.frame_id and s.frame_id not in no_tf_for})
    messages: list[tuple[str, str, int, Any]] = []
    tf_type, image_type, info_type = (
        "tf2_msgs/msg/TFMessage",
        "sensor_msgs/msg/Image",
        "sensor_msgs/msg/CameraInfo",
    )
    static = m.tf(tf_ns(-1), [("base_link", f, 0.1) for f in frames_ids])
    messages.append(("/tf_static", tf_type, log_ns(-1), static))
    for i in range(-1, frames + 1):  # TF on both sides of every image
        messages.append(
            ("/tf", tf_type, log_ns(i) + 500_000, m.tf(tf_ns(i), [("odom", "base_link", 0.5 * i)]))
        )
    for i in range(frames):
        for offset, s in enumerate(streams):
            log_time = log_ns(i) + 1_000_000 + offset * 1000  # each driver's latency
            if s.encoding == "info":
                messages.append((s.topic, info_type, log_time, m.info(camera_ns(i), s)))
            else:
                messages.append((s.topic, image_type, log_time, m.image(camera_ns(i), s)))
    messages.sort(key=lambda x: x[2])
    return _write(out, store, ros1, messages)


def _write(out: Path, store: Any, ros1: bool, messages: list[tuple[str, str, int, Any]]) -> Path:
    if ros1:
        from rosbags.rosbag1 import Writer

        with Writer(out) as writer:
            connections = {}
            for topic, msgtype, log_time, msg in messages:
                if topic not in connections:
                    latching = 1 if topic == "/tf_static" else None
                    connections[topic] = writer.add_connection(
                        topic, msgtype, typestore=store, latching=latching
                    )
                writer.write(connections[topic], log_time, store.serialize_ros1(msg, msgtype))
        return out
    from rosbags.rosbag2 import StoragePlugin, Writer

    with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = {}
        for topic, msgtype, log_time, msg in messages:
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=store)
            writer.write(connections[topic], log_time, store.serialize_cdr(msg, msgtype))
    return out


def without_frame_ids(layout: str) -> str:
    """A copy of ``layout`` whose image and camera-info headers name no frame (a driver left it
    empty), registered under a new name."""
    name = f"{layout}-no-frame"
    LAYOUTS[name] = [Stream(s.topic, s.encoding, "", s.value) for s in LAYOUTS[layout]]
    return name

"""Bags written from the sample rig with extra streams (a second depth camera, odd encodings)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader

from otas_logs.geometry.camera import CameraIntrinsics
from otas_logs.geometry.transforms import RigidTransform, quat_from_rpy
from otas_logs.ros import messages as msgs
from otas_logs.ros.typestore import ros2_typestore
from otas_logs.sample import SampleRig
from otas_logs.sample.render import render_view
from otas_logs.writers.mcap_ros2 import QOS_LATCHED, Ros2McapWriter
from tests.conftest import SMALL

DEPTH2_TOPIC = "/depth_cam/depth/image_rect_raw"
DEPTH2_INFO = "/depth_cam/depth/camera_info"
DEPTH2_FRAME = "depth_cam_optical_frame"
# the second camera: 6 cm to the right, 2 cm down, slightly yawed, in the colour optical frame
COLOR_FROM_DEPTH2 = RigidTransform((0.06, 0.02, 0.0), tuple(quat_from_rpy(0.0, 0.03, 0.0)))


def write_custom_bag(
    path: Path,
    *,
    rgb_encoding: str = "rgb8",
    second_depth: bool = False,
    static_tf: bool = True,
    chunk_size: int = 1 << 20,
) -> SampleRig:
    """The sample drive written frame by frame, optionally with an unregistered depth camera."""
    rig = SampleRig.build(SMALL)
    depth2 = CameraIntrinsics(240, 180, 140.0, 140.0, 119.5, 89.5)  # denser than the colour grid
    with open(path, "wb") as stream:
        w = Ros2McapWriter(stream, chunk_size=chunk_size)
        for topic, kind in (
            ("/tf", "tf2_msgs/msg/TFMessage"),
            ("/camera/color/image_raw", "sensor_msgs/msg/Image"),
            ("/camera/color/camera_info", "sensor_msgs/msg/CameraInfo"),
            ("/camera/aligned_depth_to_color/image_raw", "sensor_msgs/msg/Image"),
        ):
            w.add_topic(topic, kind)
        w.add_topic("/tf_static", "tf2_msgs/msg/TFMessage", qos=QOS_LATCHED)
        if second_depth:
            w.add_topic(DEPTH2_TOPIC, "sensor_msgs/msg/Image")
            w.add_topic(DEPTH2_INFO, "sensor_msgs/msg/CameraInfo")
        start = rig.odom_from_base.stamps_ns[0]
        statics = [(start, "base_link", "camera_link", rig.base_from_link)]
        statics.append((start, "camera_link", "camera_color_optical_frame", rig.link_from_optical))
        statics.append((start, "camera_color_optical_frame", DEPTH2_FRAME, COLOR_FROM_DEPTH2))
        if static_tf:
            w.write("/tf_static", msgs.tf_message_msg(statics), log_time_ns=start)
        for stamp, tf in zip(rig.odom_from_base.stamps_ns, rig.odom_from_base.transforms, strict=True):
            w.write("/tf", msgs.tf_message_msg([(stamp, "odom", "base_link", tf)]), log_time_ns=stamp + 1)
        for i in range(4):
            stamp = rig.color_stamp_ns(i)
            view = rig.render(stamp, with_color=True)
            frame = "camera_color_optical_frame"
            image = msgs.image_msg(stamp, frame, view.rgb, "rgb8")
            image.encoding = rgb_encoding  # lets tests write encodings no reader knows
            w.write("/camera/color/image_raw", image, log_time_ns=stamp + 2)
            w.write(
                "/camera/color/camera_info",
                msgs.camera_info_msg(stamp, frame, rig.intrinsics),
                log_time_ns=stamp + 3,
            )
            depth_mm = np.where(
                np.isfinite(view.depth_m) & (view.depth_m < 20), np.round(view.depth_m * 1000), 0
            )
            w.write(
                "/camera/aligned_depth_to_color/image_raw",
                msgs.image_msg(stamp, frame, depth_mm.astype(np.uint16), "16UC1"),
                log_time_ns=stamp + 4,
            )
            if second_depth:
                pose = rig.world_from_camera(stamp) @ COLOR_FROM_DEPTH2.matrix()
                other = render_view(rig.scene, pose, depth2, with_color=False).depth_m
                other_mm = np.where(np.isfinite(other) & (other < 20), np.round(other * 1000), 0).astype(
                    np.uint16
                )
                w.write(
                    DEPTH2_TOPIC,
                    msgs.image_msg(stamp, DEPTH2_FRAME, other_mm, "16UC1"),
                    log_time_ns=stamp + 5,
                )
                w.write(DEPTH2_INFO, msgs.camera_info_msg(stamp, DEPTH2_FRAME, depth2), log_time_ns=stamp + 6)
        w.finish()
    return rig


# (message, log time) -> the message to write (edited in place or new) and its log time
Edit = Callable[[Any, int], tuple[Any, int]]


def rewrite_bag(
    src: Path, dst: Path, edits: dict[str, Edit], *, drop: tuple[str, ...] = (), log_time: int | None = None
) -> Path:
    """A copy of a ROS 2 MCAP with the messages of some topics edited, some topics dropped, and
    optionally every log time replaced by ``log_time``; untouched messages keep their bytes."""
    store = ros2_typestore()
    with open(src, "rb") as stream, open(dst, "wb") as out:
        reader = make_reader(stream)
        writer = Ros2McapWriter(out)
        for channel in reader.get_summary().channels.values():
            if channel.topic not in drop:
                schema = reader.get_summary().schemas[channel.schema_id]
                qos = channel.metadata.get("offered_qos_profiles", "")
                writer.add_topic(channel.topic, schema.name, **({"qos": qos} if qos else {}))
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            if channel.topic in drop:
                continue
            data, when = bytes(message.data), message.log_time
            if channel.topic in edits:
                msg, when = edits[channel.topic](store.deserialize_cdr(data, schema.name), when)
                data = bytes(store.serialize_cdr(msg, schema.name))
            writer.write_raw(channel.topic, data, log_time_ns=when if log_time is None else log_time)
        writer.finish()
    return dst


def assert_same_frames(ours: list, expected: list, *, count: int = 12) -> None:
    """Two reads of one recording give the same frames: stamps, intrinsics, pixels, depth, poses."""
    assert len(ours) == len(expected) == count
    for a, b in zip(ours, expected, strict=True):
        assert a.stamp_ns == b.stamp_ns and a.intrinsics == b.intrinsics
        np.testing.assert_array_equal(a.rgb, b.rgb)
        np.testing.assert_array_equal(a.depth_m, b.depth_m)
        np.testing.assert_allclose(a.world_from_camera, b.world_from_camera, atol=1e-9)

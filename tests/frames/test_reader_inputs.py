"""The reader on less common inputs: ROS 1 messages in MCAP, damaged files, ambiguous topics."""

from __future__ import annotations

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer
from rosbags.highlevel import AnyReader

from otas_logs.errors import InputLogError, UsageError
from otas_logs.frames import FrameReader, ReaderOptions
from otas_logs.frames.registration import undistort_depth, undistort_rgb, undistorted
from otas_logs.frames.topics import resolve_topics
from otas_logs.geometry.camera import CameraIntrinsics
from otas_logs.ros import messages as msgs
from otas_logs.ros.typestore import ros2_typestore
from otas_logs.sample import SampleRig
from otas_logs.sources.summary import TopicSummary
from otas_logs.writers.mcap_ros2 import Ros2McapWriter
from tests._bagdata import copy_channels
from tests.conftest import SMALL


def test_ros1_messages_in_mcap(sample_ros1_bag, sample_bag, tmp_path):
    path = tmp_path / "ros1.mcap"
    with AnyReader([sample_ros1_bag]) as reader, open(path, "wb") as out:
        writer = Writer(out)
        writer.start(profile="ros1", library="test")
        channels = {}
        for c in reader.connections:
            schema = writer.register_schema(
                c.msgtype.replace("/msg/", "/"), "ros1msg", c.msgdef.data.encode()
            )
            channels[c.id] = writer.register_channel(c.topic, "ros1", schema)
        for connection, timestamp, raw in reader.messages():
            writer.add_message(channels[connection.id], timestamp, raw, timestamp)
        writer.finish()
    frames = list(FrameReader(path))
    reference = list(FrameReader(sample_bag))
    assert [f.stamp_ns for f in frames] == [f.stamp_ns for f in reference]
    np.testing.assert_array_equal(frames[3].depth_m, reference[3].depth_m)
    np.testing.assert_allclose(frames[3].world_from_camera, reference[3].world_from_camera, atol=1e-12)


def test_crc_damage_is_reported(sample_bag, tmp_path):
    data = bytearray(sample_bag.read_bytes())
    with open(sample_bag, "rb") as stream:
        chunk = make_reader(stream).get_summary().chunk_indexes[1]
    middle = chunk.chunk_start_offset + chunk.chunk_length // 2
    data[middle : middle + 16] = bytes(16)
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    with pytest.raises(InputLogError, match="CRC"):
        list(FrameReader(damaged))


def test_empty_log_and_ambiguous_topics(tmp_path, sample_bag):
    empty = tmp_path / "empty.mcap"
    with open(empty, "wb") as out:
        writer = Writer(out)
        writer.start(profile="ros2", library="test")
        writer.finish()
    with pytest.raises(InputLogError, match="no colour image topic found"):
        FrameReader(empty)
    images = tuple(TopicSummary(t, "sensor_msgs/msg/Image", 1, 0, 1) for t in ("/a/image", "/b/image"))
    infos = tuple(TopicSummary(f"/{c}/camera_info", "sensor_msgs/msg/CameraInfo", 1, 0, 1) for c in "ab")
    with pytest.raises(
        UsageError, match=r"several cameras \(/a: /a/image; /b: /b/image\); choose one with `camera` NAME"
    ):
        resolve_topics(tmp_path, images + infos, ReaderOptions(), 0)
    with pytest.raises(InputLogError, match=r"no camera info for '/a/image' \(camera info topics: none\)"):
        resolve_topics(tmp_path, images, ReaderOptions(), 0)


def test_undistortion_keeps_k_and_clears_d(sample_bag):
    intr = CameraIntrinsics(64, 48, 50.0, 50.0, 31.5, 23.5, "plumb_bob", (-0.2, 0.05, 0.0, 0.0, 0.0))
    rgb = np.full((48, 64, 3), 100, np.uint8)
    out = undistort_rgb(rgb, intr)
    assert out.shape == rgb.shape and out[24, 32].tolist() == [100, 100, 100]
    depth = np.full((48, 64), 2.0, np.float32)
    undistorted_depth = undistort_depth(depth, intr)
    assert np.nanmax(undistorted_depth) == 2.0 and np.nanmin(undistorted_depth) == 2.0
    clean = undistorted(intr)
    assert clean.k.tolist() == intr.k.tolist() and not any(clean.distortion)
    # a zero-D log passes through untouched with --undistort
    frames = list(FrameReader(sample_bag, ReaderOptions(undistort=True, max_frames=1)))
    reference = next(iter(FrameReader(sample_bag)))
    np.testing.assert_array_equal(frames[0].rgb, reference.rgb)


def test_pose_stamped_topic_is_the_camera_pose(tmp_path):
    rig = SampleRig.build(SMALL)
    types = ros2_typestore().types
    path = tmp_path / "pose.mcap"
    with open(path, "wb") as stream:
        w = Ros2McapWriter(stream)
        w.add_topic("/camera/color/image_raw", "sensor_msgs/msg/Image")
        w.add_topic("/camera/color/camera_info", "sensor_msgs/msg/CameraInfo")
        w.add_topic("/camera_pose", "geometry_msgs/msg/PoseStamped")
        for stamp in rig.odom_from_base.stamps_ns[:12]:  # 50 Hz, covering the first two frames
            pose = rig.odom_from_base.at(stamp).compose(rig.base_from_link).compose(rig.link_from_optical)
            message = types["geometry_msgs/msg/PoseStamped"](
                header=msgs.header_msg(stamp, "odom"),
                pose=types["geometry_msgs/msg/Pose"](
                    position=types["geometry_msgs/msg/Point"](*pose.translation_m),
                    orientation=types["geometry_msgs/msg/Quaternion"](*pose.rotation_xyzw),
                ),
            )
            w.write("/camera_pose", message, log_time_ns=stamp + 1)
        for i in range(2):
            stamp = rig.color_stamp_ns(i)
            rgb = np.zeros((SMALL.height, SMALL.width, 3), np.uint8)
            w.write(
                "/camera/color/image_raw",
                msgs.image_msg(stamp, "camera_color_optical_frame", rgb, "rgb8"),
                log_time_ns=stamp + 2,
            )
            w.write(
                "/camera/color/camera_info",
                msgs.camera_info_msg(stamp, "camera_color_optical_frame", rig.intrinsics),
                log_time_ns=stamp + 3,
            )
        w.finish()
    frames = list(FrameReader(path, ReaderOptions(pose_topic="/camera_pose")))
    assert len(frames) == 2 and frames[0].depth_m is None and frames[0].world_frame == "odom"
    for frame in frames:
        truth = rig.world_from_camera(frame.stamp_ns)
        np.testing.assert_allclose(frame.world_from_camera, truth, atol=1e-4)  # 50 Hz re-sampled poses


def test_late_camera_info_and_absolute_start(sample_bag, tmp_path):
    """Camera info recorded only once, after the images, still serves every frame."""
    late = tmp_path / "late_info.mcap"
    with open(sample_bag, "rb") as stream, open(late, "wb") as out:
        reader = make_reader(stream)
        summary = reader.get_summary()
        writer = Writer(out)
        writer.start(profile="ros2", library="test")
        channels = copy_channels(summary, writer)
        last_info = None
        for _schema, channel, message in reader.iter_messages():
            if channel.topic == "/camera/color/camera_info":
                last_info = (channels[channel.id], message)
                continue
            writer.add_message(channels[channel.id], message.log_time, message.data, message.publish_time)
        cid, message = last_info
        writer.add_message(cid, message.log_time + 10**9, message.data, message.publish_time)
        writer.finish()
    frames = list(FrameReader(late))
    assert len(frames) == SMALL.frames
    assert {f.info_stamp_ns for f in frames} == {frames[-1].stamp_ns}
    absolute = frames[4].stamp_ns / 1e9
    selected = list(FrameReader(sample_bag, ReaderOptions(start_s=absolute - 0.001)))
    assert selected[0].stamp_ns == frames[4].stamp_ns and len(selected) == SMALL.frames - 4

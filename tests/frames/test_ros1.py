"""ROS 1 logs as ROS 1 writes them (Noetic definitions: CameraInfo D K R P, headers with seq), in a
.bag and as ros1 messages in MCAP: the same frames as the ROS 2 recording they hold."""

from __future__ import annotations

import numpy as np
import pytest

from otas_logs.frames import FrameReader
from tests.frames.conftest import assert_same_frames


def _frames(path):
    return list(FrameReader(path))


@pytest.mark.parametrize(
    ("fixture", "reference"),
    [
        ("sample_noetic_bag", "sample_bag"),
        ("sample_ros1_mcap", "sample_bag"),
        ("sample_noetic_bag_compressed", "sample_bag_compressed"),
    ],
)
def test_ros1_logs_give_the_frames_of_the_recording(fixture, reference, request):
    from rosbags.highlevel import AnyReader

    log = request.getfixturevalue(fixture)
    if log.suffix == ".bag":  # genuinely ROS 1: upper-case CameraInfo fields and a header seq
        with AnyReader([log]) as reader:
            info = next(c for c in reader.connections if c.msgtype == "sensor_msgs/msg/CameraInfo")
            assert "float64[9] K" in info.msgdef.data and "uint32 seq" in info.msgdef.data
    assert_same_frames(_frames(log), _frames(request.getfixturevalue(reference)))


def test_poses_from_a_ros1_odometry_topic(sample_noetic_bag, sample_bag):
    from otas_logs.frames.options import ReaderOptions

    options = ReaderOptions(pose_topic="/odom", max_frames=4)
    ours = list(FrameReader(sample_noetic_bag, options))
    expected = list(FrameReader(sample_bag, options))
    assert len(ours) == len(expected) == 4
    for a, b in zip(ours, expected, strict=True):
        np.testing.assert_allclose(a.world_from_camera, b.world_from_camera, atol=1e-9)


@pytest.mark.parametrize("container", ["bag", "mcap"])
@pytest.mark.parametrize("topic", ["/pose", "/amcl_pose", "/vicon"])
def test_poses_from_ros1_pose_topics_of_every_type(container, topic, sample_bag, tmp_path):
    """PoseStamped, PoseWithCovarianceStamped and TransformStamped in the Noetic definitions, in a
    .bag and as ros1 messages in MCAP, give the poses the ROS 2 recording's /odom gives."""
    from otas_logs.frames.options import ReaderOptions
    from otas_logs.sources import inspect_log
    from tests._ros1 import POSE_TOPICS, write_noetic_bag, write_ros1_mcap

    if container == "bag":
        log = write_noetic_bag(sample_bag, tmp_path / "poses.bag", pose_topics=True)
    else:
        log = write_ros1_mcap(sample_bag, tmp_path / "poses.mcap", pose_topics=True)
    types = {t.topic: t.type for t in inspect_log(log).topics}
    assert types[topic].replace("/msg/", "/") == POSE_TOPICS[topic].replace("/msg/", "/")
    child = None if topic == "/vicon" else "base_link"  # the odometry's child frame
    ours = list(FrameReader(log, ReaderOptions(pose_topic=topic, pose_child_frame=child, max_frames=4)))
    expected = list(FrameReader(sample_bag, ReaderOptions(pose_topic="/odom", max_frames=4)))
    assert len(ours) == len(expected) == 4
    for a, b in zip(ours, expected, strict=True):
        np.testing.assert_allclose(a.world_from_camera, b.world_from_camera, atol=1e-9)

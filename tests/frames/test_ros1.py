"""ROS 1 logs as ROS 1 writes them (Noetic definitions: CameraInfo D K R P, headers with seq), in a
.bag and as ros1 messages in MCAP: the same frames as the ROS 2 recording they hold."""

from __future__ import annotations

import numpy as np
import pytest

from otas_logs.frames import FrameReader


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
    ours, expected = _frames(log), _frames(request.getfixturevalue(reference))
    assert len(ours) == len(expected) == 12
    for a, b in zip(ours, expected, strict=True):
        assert a.stamp_ns == b.stamp_ns and a.intrinsics == b.intrinsics
        np.testing.assert_array_equal(a.rgb, b.rgb)
        np.testing.assert_array_equal(a.depth_m, b.depth_m)
        np.testing.assert_allclose(a.world_from_camera, b.world_from_camera, atol=1e-9)


def test_poses_from_a_ros1_odometry_topic(sample_noetic_bag, sample_bag):
    from otas_logs.frames.options import ReaderOptions

    options = ReaderOptions(pose_topic="/odom", max_frames=4)
    ours = list(FrameReader(sample_noetic_bag, options))
    expected = list(FrameReader(sample_bag, options))
    assert len(ours) == len(expected) == 4
    for a, b in zip(ours, expected, strict=True):
        np.testing.assert_allclose(a.world_from_camera, b.world_from_camera, atol=1e-9)

"""Logs written without ROS (the Foxglove SDK's schemas, protobuf and JSON) and colour recorded as
H.264 video (Foxglove's CompressedVideo, and ROS 2's foxglove_msgs/msg/CompressedVideo)."""

from __future__ import annotations

import numpy as np
import pytest

from otas_logs.frames import FrameReader, ReaderOptions
from otas_logs.sources import video
from otas_logs.sources.video import is_keyframe
from tests import _foxglove as fx


def _reds(frames):
    return [int(f.rgb[..., 0].mean().round()) for f in frames]


def test_a_foxglove_sdk_protobuf_log_reads_colour_depth_calibration_and_transforms(tmp_path):
    reader = FrameReader(fx.write_protobuf_log(tmp_path / "sdk.mcap"))
    t = reader.topics
    assert (t.rgb, t.depth, t.camera_info) == ("/camera/image", "/camera/depth", "/camera/calibration")
    assert set(t.tf) == {"/transforms", "/tf_static"}
    frames = list(reader)
    assert _reds(frames) == [fx.red(i) for i in range(6)]
    assert all(np.nanmax(f.depth_m) == np.nanmin(f.depth_m) == np.float32(2.0) for f in frames)
    assert frames[0].intrinsics.fx == 40.0 and frames[0].frame_id == fx.CAMERA
    # world -> base moves 0.5 m per frame; base -> camera is the static 1 m mount
    np.testing.assert_allclose(frames[3].world_from_camera[:3, 3], [1.5, 0.0, 1.0])


def test_foxglove_json_messages_read_like_protobuf(tmp_path):
    frames = list(FrameReader(fx.write_json_log(tmp_path / "json.mcap")))
    assert _reds(frames) == [fx.red(i) for i in range(4)]
    np.testing.assert_allclose(frames[2].world_from_camera[:3, 3], [1.0, 0.0, 0.0])


@pytest.mark.parametrize("writer", ["protobuf", "ros2"])
def test_h264_video_decodes_in_stream_order(tmp_path, writer):
    log = (
        fx.write_protobuf_log(tmp_path / "v.mcap", video=True, frames=12)
        if writer == "protobuf"
        else fx.write_ros2_video_log(tmp_path / "v.mcap", frames=12)
    )
    reader = FrameReader(log)
    frames = list(reader)
    assert reader.topics.rgb_type == "foxglove_msgs/CompressedVideo"
    assert len(frames) == 12
    assert all(abs(got - fx.red(i)) <= 3 for i, got in enumerate(_reds(frames)))  # lossy, crf 10


def test_start_seeks_to_the_keyframe_before_it(tmp_path, monkeypatch):
    """Frames 7.. selected: packets 5 (a keyframe, every 5th) and 6 are decoded first, 0..4 never."""
    log = fx.write_protobuf_log(tmp_path / "v.mcap", video=True, frames=12)
    decoded = []
    original = video.VideoDecoder._decode
    monkeypatch.setattr(
        video.VideoDecoder, "_decode", lambda self, data: decoded.append(data) or original(self, data)
    )
    start_s = (7 * fx.PERIOD_NS + fx.PERIOD_NS + 500_000) / 1e9  # after frame 6's log time, before 7's
    frames = list(FrameReader(log, ReaderOptions(start_s=start_s)))
    assert [f.stamp_ns for f in frames] == [fx.START_NS + i * fx.PERIOD_NS for i in range(7, 12)]
    assert all(abs(got - fx.red(i)) <= 3 for i, got in zip(range(7, 12), _reds(frames), strict=True))
    assert len(decoded) == 7 and is_keyframe("h264", decoded[0])


def test_a_recording_that_starts_inside_a_group_skips_to_its_first_keyframe(tmp_path):
    reader = FrameReader(fx.write_protobuf_log(tmp_path / "v.mcap", video=True, frames=12, first=2))
    frames = list(reader)
    assert [f.stamp_ns for f in frames] == [fx.START_NS + i * fx.PERIOD_NS for i in range(5, 12)]
    assert reader.report.skipped["video frame not decodable"] == 3


def test_keyframes_are_found_in_annex_b_access_units():
    packets = fx.h264_packets(6, gop=3)
    assert [is_keyframe("h264", data) for data, _ in packets] == [key for _, key in packets]
    assert [key for _, key in packets] == [True, False, False, True, False, False]
    assert is_keyframe("vp9", b"\x00") is None


def test_a_calibration_without_nine_k_values_is_one_line_naming_the_topic(tmp_path, capsys):
    from otas_logs.cli import main

    broken = fx.write_json_log(tmp_path / "broken.mcap", k=[])
    assert main(["frames", str(broken)]) == 1
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "/camera/calibration" in line and "K has 0 values, expected 9" in line


def test_a_video_format_that_is_not_decoded_is_one_line(tmp_path, capsys):
    from otas_logs.cli import main

    log = fx.write_protobuf_log(tmp_path / "v.mcap", video=True, video_format="mjpeg")
    assert main(["frames", str(log)]) == 1
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith(f"error: {log}: '/camera/video' at stamp 2025-12-17 19:33:20.000 UTC: ")
    assert "video format 'mjpeg' (supported: av1, h264, h265, hevc, vp9)" in line

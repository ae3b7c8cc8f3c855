"""Topic pairing on logs laid out as real drivers publish them: the colour stream, its camera info
and its registered depth are found with default flags, and every stream not read is named."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from otas_logs.errors import InputLogError, UsageError
from otas_logs.frames import FrameReader, ReaderOptions
from tests._drivers import EXPECTED, LAYOUTS, ROS1_LAYOUTS, without_frame_ids, write_driver_log

PICKED = [name for name, expected in EXPECTED.items() if expected is not None]


def _logs(tmp_path: Path, layout: str) -> list[Path]:
    """The layout as its recorder writes it; a ROS 2 bag also as the bare .mcap inside it."""
    bag = write_driver_log(tmp_path / (f"{layout}.bag" if layout in ROS1_LAYOUTS else layout), layout)
    return [bag] if layout in ROS1_LAYOUTS else [bag, next(bag.glob("*.mcap"))]


@pytest.mark.parametrize("layout", PICKED)
def test_each_driver_layout_reads_its_registered_depth_by_default(layout, tmp_path):
    expected = EXPECTED[layout]
    for log in _logs(tmp_path, layout):
        reader = FrameReader(log)
        t = reader.topics
        assert (t.rgb, t.depth, t.camera_info) == expected, log
        frames = list(reader)
        assert len(frames) == 5
        # the registered stream's 2 m, never the unregistered depth's 3 m or a confidence map
        assert all(np.nanmin(f.depth_m) == np.nanmax(f.depth_m) == pytest.approx(2.0) for f in frames)
        assert frames[0].rgb[..., 0].max() == 10  # the preferred colour stream's pixels
        assert frames[0].world_from_camera is not None and frames[0].world_frame == "odom"
        unread = {
            s.topic
            for s in LAYOUTS[layout]
            if s.encoding not in ("info", "mono8") and s.topic not in expected
            and "confidence" not in s.topic and "/ir/" not in s.topic
        }  # fmt: skip
        named = " ".join(reader.report.warnings)
        assert all(topic in named for topic in unread), (unread, reader.report.warnings)


def test_depth_is_told_by_its_encoding_not_its_name(tmp_path):
    """An OAK-D's depth is on ``stereo/image_raw``: chosen with --rgb, it is still paired."""
    log = write_driver_log(tmp_path / "oak", "oakd")
    reader = FrameReader(log, ReaderOptions(rgb_topic="/oak/rgb/image_raw"))
    assert reader.topics.depth == "/oak/stereo/image_raw"
    assert reader.report.warnings == []


def test_a_rig_under_one_prefix_pairs_each_camera_with_its_own_depth(tmp_path):
    log = write_driver_log(tmp_path / "rig", "rig")
    with pytest.raises(
        UsageError, match=r"several cameras \(/robot/cam_front: .*; /robot/cam_left: .*`rgb_topic`"
    ):
        FrameReader(log)
    for cam in ("cam_front", "cam_left"):
        reader = FrameReader(log, ReaderOptions(rgb_topic=f"/robot/{cam}/color/image_raw"))
        assert reader.topics.depth == f"/robot/{cam}/aligned_depth_to_color/image_raw"
        assert reader.topics.camera_info == f"/robot/{cam}/color/camera_info"
        other = "cam_left" if cam == "cam_front" else "cam_front"
        assert any(
            f"`rgb_topic` /robot/{other}/color/image_raw reads it" in w for w in reader.report.warnings
        )


def test_a_zed_keeps_its_rgb_stream_and_says_left_and_right_are_not_read(tmp_path):
    reader = FrameReader(write_driver_log(tmp_path / "zed", "zed"))
    warned = "\n".join(reader.report.warnings)
    assert "/zed/zed_node/left/image_rect_color is not read: another stream of camera" in warned
    assert "`rgb_topic` /zed/zed_node/right/image_rect_color reads it" in warned
    left = FrameReader(
        write_driver_log(tmp_path / "zed2", "zed"),
        ReaderOptions(rgb_topic="/zed/zed_node/left/image_rect_color"),
    )
    assert left.topics.depth == "/zed/zed_node/depth/depth_registered"
    assert next(iter(left)).rgb[..., 0].max() == 20


def test_no_depth_asked_for_names_no_depth_stream(tmp_path):
    log = write_driver_log(tmp_path / "rs.bag", "realsense-ros1")
    reader = FrameReader(log, ReaderOptions(depth_topic=""))
    assert reader.topics.depth is None
    assert not any("depth" in w.split(" is not read")[0] for w in reader.report.warnings)


def test_images_with_an_empty_frame_id_say_so_and_camera_frame_reads_them(tmp_path):
    """The TF tree still has the optical frame; the images' headers leave it out."""
    layout = without_frame_ids("oakd")
    log = write_driver_log(tmp_path / "oak", layout, ros1=False)
    with pytest.raises(InputLogError, match=r"empty frame_id.*`camera_frame`"):
        list(FrameReader(log))
    with pytest.raises(InputLogError, match=r"empty frame_id.*`camera_frame`"):
        list(FrameReader(log, ReaderOptions(world_frame="odom")))
    frames = list(FrameReader(log, ReaderOptions(camera_frame="base_link")))
    assert len(frames) == 5 and frames[0].frame_id == "base_link"
    np.testing.assert_allclose(frames[1].world_from_camera[:3, 3], [0.5, 0, 0])


def test_info_prints_each_camera_and_why_its_topics_pair(tmp_path):
    from click.testing import CliRunner

    from otas_logs.cli.app import cli

    log = write_driver_log(tmp_path / "kinect.bag", "kinect")
    text = CliRunner().invoke(cli, ["info", str(log)])
    assert text.exit_code == 0, text.output
    cameras = text.output.split("cameras:\n", 1)[1]
    assert "  /rgb\n    colour:      /rgb/image_raw\n    depth:       /depth_to_rgb/image_raw\n" in cameras
    assert "in the colour frame 'rgb_camera_link' (registered)" in cameras
    assert "not read: /depth/image_raw: another depth of camera /rgb/image_raw; --depth uses it" in cameras
    assert "not read: /ir/image_raw: not a colour or depth image (encoding mono16)" in cameras
    report = json.loads(
        CliRunner().invoke(cli, ["info", "--json", str(write_driver_log(tmp_path / "z", "zed"))]).output
    )
    assert [(c["name"], c["rgb"], c["depth"]) for c in report["cameras"]] == [
        ("/zed/zed_node", "/zed/zed_node/rgb/image_rect_color", "/zed/zed_node/depth/depth_registered"),
        ("/zed/zed_node/right", "/zed/zed_node/right/image_rect_color", None),
    ]
    kinds = {i["topic"]: i["kind"] for i in report["images"]}
    assert kinds["/zed/zed_node/confidence/confidence_map"] == "other"


def test_a_repeated_rgb_reads_each_named_camera_none_dropped(tmp_path, capsys):
    import json

    from otas_logs.cli import main

    log = write_driver_log(tmp_path / "rig", "rig")
    front, left = "/robot/cam_front/color/image_raw", "/robot/cam_left/color/image_raw"
    assert main(["frames", str(log), "--rgb", front, "--rgb", left, "--jsonl"]) == 0
    records = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert sorted({r["rgb_topic"] for r in records}) == [front, left] and len(records) == 10
    depth = "/robot/cam_front/depth/image_rect_raw"  # a stream, but no camera's colour
    assert main(["frames", str(log), "--rgb", front, "--rgb", depth]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith(f"error: {log}: --rgb '{depth}' is not the colour stream of a camera (cameras: ")
    assert main(["frames", str(log), "--rgb", front, "--rgb", front]) == 2
    assert "--rgb names one topic twice" in capsys.readouterr().err
    assert main(["frames", str(log), "--rgb", front, "--rgb", left, "--depth", depth]) == 2
    assert "without --camera, --depth and --camera-info" in capsys.readouterr().err


def test_a_ros1_bag_is_told_by_its_bytes_not_its_name(tmp_path):
    """rosbag record's interrupted ``.bag.active``, or a bag renamed without its suffix."""
    bag = write_driver_log(tmp_path / "kinect.bag", "kinect")
    for name in ("kinect.bag.active", "kinect"):
        renamed = tmp_path / "renamed" / name
        renamed.parent.mkdir(exist_ok=True)
        renamed.write_bytes(bag.read_bytes())
        frames = list(FrameReader(renamed))
        assert len(frames) == 5 and frames[0].depth_m is not None
        renamed.unlink()


def test_a_grey_camera_is_read_and_loses_to_a_colour_twin(tmp_path):
    from tests._drivers import LAYOUTS, Stream

    LAYOUTS["mono"] = [
        Stream("/cam0/image_raw", "mono8", "cam0_optical"),
        Stream("/cam0/camera_info", "info", "cam0_optical"),
    ]
    reader = FrameReader(write_driver_log(tmp_path / "mono", "mono", ros1=False))
    assert reader.topics.rgb == "/cam0/image_raw" and len(list(reader)) == 5
    LAYOUTS["mono+colour"] = [*LAYOUTS["mono"], Stream("/cam0/image_color", "rgb8", "cam0_optical", 10)]
    reader = FrameReader(write_driver_log(tmp_path / "both", "mono+colour", ros1=False))
    assert reader.topics.rgb == "/cam0/image_color"

"""Frame assembly end to end on the sample bag and on the same content in other containers."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from otas_logs.cli import main
from otas_logs.errors import InputLogError, OtasError, UsageError
from otas_logs.frames import FrameReader, ReaderOptions, same_size_batches
from otas_logs.sample import SampleRig
from tests.conftest import SMALL
from tests.frames.conftest import DEPTH2_TOPIC, write_custom_bag


def _frames(path, **options):
    reader = FrameReader(path, ReaderOptions(**options))
    return list(reader), reader


@pytest.fixture(scope="module")
def sample_frames(sample_bag):
    return _frames(sample_bag)


def test_poses_and_depth_match_the_generator(sample_frames):
    frames, reader = sample_frames
    rig = SampleRig.build(SMALL)
    assert len(frames) == SMALL.frames and reader.report.skipped == {}
    for i, frame in enumerate(frames):
        assert frame.stamp_ns == rig.color_stamp_ns(i) == frame.info_stamp_ns
        assert frame.depth_stamp_ns == rig.depth_stamp_ns(i)
        truth = rig.world_from_camera(frame.stamp_ns)
        np.testing.assert_allclose(frame.world_from_camera[:3, 3], truth[:3, 3], atol=1e-6)
        np.testing.assert_allclose(frame.world_from_camera[:3, :3], truth[:3, :3], atol=1e-6)
        assert frame.world_frame == "odom" and frame.frame_id == "camera_color_optical_frame"
        rendered = rig.render(frame.depth_stamp_ns, with_color=False).depth_m
        valid = np.isfinite(rendered) & (rendered <= 20.0)
        expected = np.where(valid, np.round(np.where(valid, rendered, 0) * 1000) / 1000, np.nan).astype(
            np.float32
        )
        np.testing.assert_array_equal(frame.depth_m, expected)
        assert frame.rgb.shape == (SMALL.height, SMALL.width, 3) and frame.rgb.dtype == np.uint8
        assert frame.intrinsics == rig.intrinsics


def test_compressed_bag_reads_to_the_same_frames(sample_frames, sample_bag_compressed):
    raw, _ = sample_frames
    jpeg, reader = _frames(sample_bag_compressed)
    assert reader.topics.rgb == "/camera/color/image_raw/compressed"
    assert [f.stamp_ns for f in jpeg] == [f.stamp_ns for f in raw]
    for a, b in zip(raw, jpeg, strict=True):
        np.testing.assert_array_equal(a.world_from_camera, b.world_from_camera)
        np.testing.assert_array_equal(a.depth_m, b.depth_m)
        assert np.abs(a.rgb.astype(int) - b.rgb.astype(int)).mean() < 8


def test_other_containers_read_to_the_same_frames(
    sample_frames, sample_ros1_bag, sample_db3_folder, sample_mcap_folder
):
    reference, _ = sample_frames
    for path in (
        sample_ros1_bag,
        sample_db3_folder,
        next(sample_db3_folder.glob("*.db3")),
        sample_mcap_folder,
    ):
        frames, _ = _frames(path)
        assert [f.stamp_ns for f in frames] == [f.stamp_ns for f in reference], path
        for a, b in zip(reference, frames, strict=True):
            np.testing.assert_array_equal(a.rgb, b.rgb)
            np.testing.assert_array_equal(a.depth_m, b.depth_m)
            np.testing.assert_allclose(a.world_from_camera, b.world_from_camera, atol=1e-12)


def test_pose_topic_gives_the_tf_poses(sample_frames, sample_bag):
    reference, _ = sample_frames
    frames, reader = _frames(sample_bag, pose_topic="/odom")
    assert reader.topics.pose == "/odom"
    for a, b in zip(reference, frames, strict=True):
        np.testing.assert_allclose(a.world_from_camera, b.world_from_camera, atol=1e-9)


def test_selection_stride_limits_and_keyframes(sample_bag):
    frames, _ = _frames(sample_bag, stride=3)
    assert [f.index for f in frames] == list(range(len(frames))) and len(frames) == 4
    # the selection is on log time: the colour images logged from 0.3 s to 0.75 s after the start
    everything, reader = _frames(sample_bag)
    start = reader.topics.start_ns
    logged = [f.stamp_ns for f in everything if 0.3e9 <= f.rgb_log_time_ns - start < 0.75e9]
    frames, _ = _frames(sample_bag, start_s=0.3, end_s=0.75)
    assert [f.stamp_ns for f in frames] == logged and len(logged) >= 4
    rig = SampleRig.build(SMALL)
    assert set(logged) <= {rig.color_stamp_ns(i) for i in range(2, 8)}  # 0.04 s + i / 10 Hz
    assert len(_frames(sample_bag, max_frames=5)[0]) == 5
    frames, reader = _frames(sample_bag, min_translation_m=0.4)
    moves = [
        np.linalg.norm(b.world_from_camera[:3, 3] - a.world_from_camera[:3, 3])
        for a, b in itertools.pairwise(frames)
    ]
    assert len(frames) < SMALL.frames and min(moves) >= 0.4 and reader.report.skipped["not a keyframe"] > 0
    assert [len(b) for b in same_size_batches(FrameReader(sample_bag), 5)] == [5, 5, 2]
    no_pose, _ = _frames(sample_bag, with_pose=False, depth_topic="")
    assert no_pose[0].world_from_camera is None and no_pose[0].depth_m is None


def test_unregistered_depth_is_reprojected(tmp_path):
    path = tmp_path / "two_depth.mcap"
    write_custom_bag(path, second_depth=True)
    registered, _ = _frames(path)
    other, reader = _frames(path, depth_topic=DEPTH2_TOPIC)
    assert reader.topics.depth_camera_info == "/depth_cam/depth/camera_info"
    for a, b in zip(registered, other, strict=True):
        assert b.depth_m.shape == a.depth_m.shape
        both = np.isfinite(a.depth_m) & np.isfinite(b.depth_m)
        assert both.mean() > 0.3
        # nearest-pixel splatting moves a point by up to half a pixel: a relative error on slanted ground
        relative = np.abs(a.depth_m[both] - b.depth_m[both]) / a.depth_m[both]
        assert np.median(relative) < 0.01 and np.mean(relative < 0.05) > 0.98


def test_truncated_mcap_yields_complete_frames_and_warns(tmp_path):
    path = tmp_path / "long.mcap"
    write_custom_bag(path, chunk_size=32 * 1024)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.8)])
    full, _ = _frames(path)
    frames, reader = _frames(cut)
    assert 0 < len(frames) <= len(full)
    assert any("complete messages recovered" in w for w in reader.report.warnings)
    for a, b in zip(full, frames, strict=False):
        np.testing.assert_array_equal(a.rgb, b.rgb)


def test_bad_inputs_are_clear_errors(tmp_path, sample_bag, capsys):
    path = tmp_path / "nv21.mcap"
    write_custom_bag(path, rgb_encoding="nv21")
    # an encoding the decoder does not read is no colour stream: said, and --rgb says why
    with pytest.raises(OtasError, match=r"no colour image topic found .*\(other: encoding nv21\)"):
        _frames(path)
    with pytest.raises(OtasError, match="unsupported colour image encoding 'nv21'"):
        _frames(path, rgb_topic="/camera/color/image_raw")
    with pytest.raises(
        UsageError, match=r"`depth_topic` '/nope' is not in the log \(topics: .*/camera/color/image_raw"
    ):
        _frames(sample_bag, depth_topic="/nope")
    no_static = tmp_path / "no_static.mcap"
    write_custom_bag(no_static, static_tf=False)
    with pytest.raises(InputLogError, match="camera_color_optical_frame"):
        _frames(no_static)
    with pytest.raises(InputLogError, match=r"'map' is not in the TF tree"):
        _frames(sample_bag, world_frame="map")
    assert main(["frames", str(tmp_path / "missing.mcap")]) == 2
    (tmp_path / "junk.mcap").write_bytes(b"junk")
    assert main(["frames", str(tmp_path / "junk.mcap")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert all(line.startswith("error: ") for line in err) and len(err) == 2


def test_frames_cli_jsonl(sample_bag, capsys):
    assert main(["frames", str(sample_bag), "--jsonl", "--max-frames", "3"]) == 0
    captured = capsys.readouterr()
    lines = [json.loads(line) for line in captured.out.splitlines()]
    assert len(lines) == 3 and "3 frames" in captured.err
    keys = {
        "camera",
        "rgb_topic",
        "stamp_ns",
        "rgb_stamp_ns",
        "depth_stamp_ns",
        "info_stamp_ns",
        "width",
        "height",
        "valid_depth_fraction",
        "world_from_camera",
    }
    assert set(lines[0]) == keys
    assert (lines[0]["camera"], lines[0]["rgb_topic"]) == ("/camera", "/camera/color/image_raw")
    assert len(lines[0]["world_from_camera"]) == 16 and lines[0]["world_from_camera"][15] == 1.0
    assert main(["frames", str(sample_bag), "--jsonl", "--no-pose", "--max-frames", "1"]) == 0
    assert json.loads(capsys.readouterr().out)["world_from_camera"] is None
    assert main(["frames", str(sample_bag)]) == 0
    assert "stamp_ns" in capsys.readouterr().out


def test_frames_of_mixed_sizes_are_batched_by_size_within_a_window():
    from types import SimpleNamespace

    from otas_logs.frames.reader import mixed_size_batches, size_groups

    def item(name, height):
        return SimpleNamespace(name=name, rgb=np.zeros((height, 4, 3), np.uint8))

    # two cameras interleaved, 8 and 6 pixels high: same_size_batches would give batches of one
    items = [item(f"{c}{i}", h) for i in range(3) for c, h in (("a", 8), ("b", 6))]
    assert size_groups(items, 2) == [[0, 2], [4], [1, 3], [5]]
    batches = [[x.name for x in b] for b in mixed_size_batches(items, 2, window=4)]
    assert batches == [["a0", "a1"], ["b0", "b1"], ["a2"], ["b2"]]
    assert [len(b) for b in same_size_batches(items, 2)] == [1] * 6

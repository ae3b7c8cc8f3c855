"""Inputs the reader must not turn into wrong frames: non-finite or zero-quaternion transforms, TF
cycles, camera infos that cannot project, a camera info of another size, log times that never advance."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from otas_logs.cli import main
from otas_logs.errors import InputLogError, UsageError
from otas_logs.frames import FrameReader, ReaderOptions
from otas_logs.frames.assembler import FrameAssembler
from otas_logs.frames.records import ReadReport
from otas_logs.frames.tf_buffer import TfCycleError
from otas_logs.frames.topics import ResolvedTopics
from otas_logs.geometry.camera import CameraIntrinsics
from otas_logs.geometry.transforms import RigidTransform
from otas_logs.ros import messages as msgs
from otas_logs.sources.log_message import LogMessage
from tests.frames.conftest import rewrite_bag

INFO = "/camera/color/camera_info"


def _strict_json(line: str) -> dict:
    def refuse(constant: str) -> None:
        raise ValueError(f"not JSON: {constant}")

    return json.loads(line, parse_constant=refuse)


def _numbered(edit):
    """An edit applied to the n-th message of its topic, n counted from 0."""
    seen = {"n": 0}

    def apply(msg, when):
        edit(msg, seen["n"])
        seen["n"] += 1
        return msg, when

    return apply


def _spoil_tf(msg, n):
    t = msg.transforms[0].transform
    if n == 3:
        t.rotation.x = t.rotation.y = t.rotation.z = t.rotation.w = math.nan
    elif n == 6:
        t.rotation.x = t.rotation.y = t.rotation.z = t.rotation.w = 0.0
    elif n == 9:
        t.translation.x = math.inf


def _spoil_odom(msg, n):
    if n in (3, 6):
        msg.pose.pose.orientation.w = math.nan
    elif n == 9:
        msg.pose.pose.position.y = math.nan


def test_non_finite_and_zero_quaternion_transforms_are_ignored_and_counted(sample_bag, tmp_path, capsys):
    path = rewrite_bag(sample_bag, tmp_path / "nan_tf.mcap", {"/tf": _numbered(_spoil_tf)})
    reader = FrameReader(path)
    frames = list(reader)
    assert len(frames) == 12 and all(np.isfinite(f.world_from_camera).all() for f in frames)
    what = "transforms ignored on /tf: NaN, inf or a zero quaternion"
    assert reader.report.notes[what] == 3 and f"3 {what}" in reader.report.describe()
    assert any(w.startswith(f"3 {what} (first: /tf odom -> base_link:") for w in reader.report.warnings)
    assert main(["frames", str(path), "--jsonl"]) == 0
    captured = capsys.readouterr()
    records = [_strict_json(line) for line in captured.out.splitlines()]
    assert len(records) == 12 and all(r["world_from_camera"] is not None for r in records)
    assert "warning: 3 transforms ignored on /tf" in captured.err


def test_non_finite_odometry_poses_are_ignored(sample_bag, tmp_path):
    path = rewrite_bag(sample_bag, tmp_path / "nan_odom.mcap", {"/odom": _numbered(_spoil_odom)})
    reader = FrameReader(path, ReaderOptions(pose_topic="/odom"))
    frames = list(reader)
    assert len(frames) == 12 and all(np.isfinite(f.world_from_camera).all() for f in frames)
    assert reader.report.notes["transforms ignored on /odom: NaN, inf or a zero quaternion"] == 3


def test_all_transforms_unusable_says_why_no_frame_was_posed(sample_bag, tmp_path):
    def zero(msg, when):
        q = msg.transforms[0].transform.rotation
        q.x = q.y = q.z = q.w = 0.0
        return msg, when

    path = rewrite_bag(sample_bag, tmp_path / "zero_q.mcap", {"/tf": zero})
    # without odom -> base_link the camera's tree is rooted at base_link: ask for odom
    with pytest.raises(
        InputLogError, match=r"'odom' is not in the TF tree.*quaternion \(0, 0, 0, 0\) has zero"
    ):
        list(FrameReader(path, ReaderOptions(world_frame="odom")))


def test_a_tf_cycle_stops_the_read_naming_its_frames(sample_bag, tmp_path, capsys):
    def loop(msg, when):
        # the optical frame as the parent of base_link: base_link -> camera_link -> optical -> base_link
        extra = msgs.tf_message_msg(
            [(0, "camera_color_optical_frame", "base_link", RigidTransform((0.1, 0.0, 0.0)))]
        )
        msg.transforms.append(extra.transforms[0])
        return msg, when

    path = rewrite_bag(sample_bag, tmp_path / "cycle.mcap", {"/tf_static": loop})
    loop_text = "base_link -> camera_link -> camera_color_optical_frame -> base_link"
    with pytest.raises(TfCycleError, match=f"/tf_static: TF cycle: {loop_text}"):
        list(FrameReader(path))
    assert main(["frames", str(path)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: /tf_static: TF cycle:") and loop_text in err[0]


@pytest.mark.parametrize(
    ("k", "message"),
    [
        ([0.0] * 9, r"fx=0, fy=0, cx=0, cy=0: focal lengths must be positive"),
        ([-100.0, 0, 80, 0, 100, 60, 0, 0, 1], r"fx=-100, fy=100.*focal lengths must be positive"),
        ([math.nan, 0, 80, 0, 100, 60, 0, 0, 1], r"fx=nan.*not finite"),
    ],
)
def test_camera_info_with_an_unusable_k_skips_the_frames_naming_the_topic(sample_bag, tmp_path, k, message):
    def spoil(msg, when):
        msg.k = np.array(k, dtype=np.float64)
        return msg, when

    path = rewrite_bag(sample_bag, tmp_path / "bad_k.mcap", {INFO: spoil})
    with pytest.raises(InputLogError, match=f"12 frames: camera info '{INFO}': K has {message}"):
        list(FrameReader(path))


def test_a_camera_info_of_another_size_says_so_not_unregistered_depth(sample_bag, tmp_path):
    def bigger(msg, when):
        msg.width, msg.height = 320, 240
        return msg, when

    path = rewrite_bag(sample_bag, tmp_path / "info_size.mcap", {INFO: bigger})
    with pytest.raises(InputLogError) as caught:
        list(FrameReader(path))
    text = str(caught.value)
    assert f"'/camera/color/image_raw' is 160x120 but camera info '{INFO}' says 320x240" in text
    assert "not registered" not in text


def _topics() -> ResolvedTopics:
    return ResolvedTopics(
        rgb="/cam/image",
        rgb_type="sensor_msgs/Image",
        depth="/cam/depth",
        depth_type="sensor_msgs/Image",
        camera_info="/cam/info",
        depth_camera_info=None,
        pose=None,
        pose_type=None,
        tf=("/tf",),
        rgb_rate_hz=None,  # log times all equal: the summary has no rate
        start_ns=None,
    )


def _message(topic: str, msg: object) -> LogMessage:
    return LogMessage(topic, "", 0, b"", lambda _data: msg)  # every log time 0


@pytest.mark.parametrize("stamp_step_ns", [33_000_000, 0])
def test_buffers_stay_bounded_when_log_times_never_advance_and_there_is_no_tf(stamp_step_ns):
    """Log times all 0 and no TF: no frame ever settles. With header stamps advancing, or all 0
    too (then pruning by stamp removes nothing), the buffers stay within their count bounds."""
    intrinsics = CameraIntrinsics(8, 6, 10.0, 10.0, 3.5, 2.5)
    report = ReadReport()
    assembler = FrameAssembler(_topics(), ReaderOptions(), report)
    rgb, depth = np.zeros((6, 8, 3), np.uint8), np.full((6, 8), 1000, np.uint16)
    longest = 0
    frames = 600
    for i in range(frames):
        stamp = i * stamp_step_ns
        for topic, msg in (
            ("/cam/image", msgs.image_msg(stamp, "cam", rgb, "rgb8")),
            ("/cam/depth", msgs.image_msg(stamp, "cam", depth, "16UC1")),
            ("/cam/info", msgs.camera_info_msg(stamp, "cam", intrinsics)),
        ):
            assert list(assembler.push(_message(topic, msg))) == []  # no TF: nothing can be posed
        longest = max(
            longest, len(assembler._pending), len(assembler._depth.stamps), len(assembler._infos.stamps)
        )
    assert longest <= 4 * assembler.max_pending <= 4 * 256
    assert longest < frames
    assert list(assembler.finish()) == []
    forced = [n for what, n in report.notes.items() if what.startswith("frames assembled without waiting")]
    if stamp_step_ns:
        assert forced == [frames - assembler.max_pending]
        assert report.skipped["no TF path"] == frames
    else:  # every colour image after the first repeats its stamp: said as such, never queued
        assert report.skipped["repeated colour stamp"] == frames - 1
        assert report.skipped["no TF path"] == 1


@pytest.mark.parametrize("value", ["nan", "inf", "0"])
def test_a_max_depth_that_leaves_no_depth_is_a_usage_error(sample_bag, capsys, value):
    """Before: NaN and 0 were accepted, and every depth pixel became invalid."""
    with pytest.raises(UsageError, match=f"`max_depth_m` {float(value)!r}|`max_depth_m` 0"):
        ReaderOptions(max_depth_m=float(value))
    assert main(["frames", str(sample_bag), "--max-depth-m", value]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "--max-depth-m" in err[0]


@pytest.mark.parametrize(
    ("model", "count"), [("plumb_bob", 1), ("plumb_bob", 10000), ("rational_polynomial", 5)]
)
def test_undistort_with_a_d_opencv_cannot_take_skips_in_one_line(sample_bag, tmp_path, capsys, model, count):
    """Before: OpenCV's multi-line assertion as an internal error."""

    def odd_d(msg, when):
        msg.d, msg.distortion_model = np.full(count, 0.01), model
        return msg, when

    log = rewrite_bag(sample_bag, tmp_path / "d.mcap", {INFO: odd_d})
    assert main(["frames", str(log), "--undistort"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "internal error" not in err[0]
    assert f"distortion model '{model}' with {count} coefficients in D" in err[0] and INFO in err[0]
    assert len(list(FrameReader(log))) == 12  # without --undistort, D is not needed


def test_an_image_that_does_not_decode_names_the_file_and_the_topic(sample_bag, tmp_path, capsys):
    def short_step(msg, when):
        if msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec > 0:
            msg.step = msg.width * 3 - 1  # one byte short of a row: not an rgb8 image
        return msg, when

    path = rewrite_bag(sample_bag, tmp_path / "step.mcap", {"/camera/color/image_raw": short_step})
    assert main(["frames", str(path), "--max-frames", "2"]) == 1
    (line,) = capsys.readouterr().err.strip().splitlines()
    # before: "error: colour 'rgb8' image 160x120: step 479 ...", no file, no topic
    assert line.startswith(f"error: {path}: '/camera/color/image_raw' at stamp ")
    assert "step 479" in line

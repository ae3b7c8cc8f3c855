"""Every camera in one pass (``--camera all``): one reader, frames of each camera with its own
colour, depth, camera info and pose; ``frames`` names the camera of each frame; ``map`` fuses
every camera's keyframes (``annotate`` and the other consumers: tests/jobs/test_cameras.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from otas_logs.cli import main
from otas_logs.errors import InputLogError, UsageError
from otas_logs.formats.provenance import read_provenance
from otas_logs.frames import FrameReader, ReaderOptions
from tests._drivers import write_driver_log

FRONT, LEFT = "/robot/cam_front", "/robot/cam_left"


@pytest.fixture
def rig(tmp_path):
    return write_driver_log(tmp_path / "rig", "rig")


def test_every_camera_is_read_in_one_pass(rig):
    reader = FrameReader(rig, ReaderOptions(camera="all"))
    assert [c.camera for c in reader.cameras] == [FRONT, LEFT]
    frames = list(reader)
    assert sorted(f.camera for f in frames) == [FRONT] * 5 + [LEFT] * 5
    for f in frames:
        assert f.topics.rgb == f"{f.camera}/color/image_raw"
        assert f.topics.depth == f"{f.camera}/aligned_depth_to_color/image_raw"
        assert np.nanmin(f.depth_m) == np.nanmax(f.depth_m) == np.float32(2.0)
        assert f.world_from_camera is not None
    assert reader.report.frames == 10
    warned = "\n".join(reader.report.warnings)
    assert "is not read: --rgb" not in warned  # no camera left out
    assert f"{FRONT}/depth/image_rect_raw is not read" in warned  # the unregistered depths are named


def test_a_camera_is_chosen_by_its_name(rig):
    reader = FrameReader(rig, ReaderOptions(camera=LEFT))
    assert [c.camera for c in reader.cameras] == [LEFT] and reader.topics.rgb == f"{LEFT}/color/image_raw"
    with pytest.raises(
        UsageError, match=r"`camera` '/robot/cam_back' is not a camera of the log \(cameras: "
    ):
        FrameReader(rig, ReaderOptions(camera="/robot/cam_back"))
    with pytest.raises(UsageError, match="without `rgb_topic`, `depth_topic` and `camera_info_topic`"):
        ReaderOptions(camera="all", rgb_topic=f"{LEFT}/color/image_raw")


@pytest.fixture
def left_without_tf(tmp_path):
    """The rig with cam_left's optical frame missing from the TF."""
    return write_driver_log(tmp_path / "rig", "rig", no_tf_for=("cam_left_color_optical_frame",))


def test_one_camera_that_gives_nothing_is_a_warning_not_an_error(left_without_tf):
    """A camera whose optical frame is not in the TF: said with its reason; the other is read."""
    log = left_without_tf
    reader = FrameReader(log, ReaderOptions(camera="all"))
    frames = list(reader)
    assert {f.camera for f in frames} == {FRONT} and len(frames) == 5
    (said,) = [w for w in reader.report.warnings if "gave no frame" in w]
    assert said.startswith(f"camera {LEFT} ({LEFT}/color/image_raw) gave no frame: ")
    assert "cam_left_color_optical_frame" in said
    with pytest.raises(InputLogError, match="no frame could be assembled"):
        list(FrameReader(log, ReaderOptions(camera=LEFT)))  # alone, it is the read's error


def test_frames_jsonl_names_the_camera_of_each_frame(rig, capsys):
    assert main(["frames", str(rig), "--camera", "all", "--jsonl"]) == 0
    records = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert sorted({(r["camera"], r["rgb_topic"]) for r in records}) == [
        (FRONT, f"{FRONT}/color/image_raw"),
        (LEFT, f"{LEFT}/color/image_raw"),
    ]
    assert main(["frames", str(rig), "--camera", "all"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split()[:2] == ["camera", "stamp_ns"] and out[1].startswith(FRONT)


def test_map_fuses_every_cameras_keyframes(rig, tmp_path):
    from tests.sinks.test_blueprints import _rows, _views

    out, rrd = tmp_path / "rig.map.mcap", tmp_path / "rig.map.rrd"
    args = ["map", str(rig), "-o", str(out), "--rrd", str(rrd), "--weights", "random", "--device", "cpu"]
    assert main([*args, "--camera", "all", "--prompt", "tree"]) == 0
    provenance = read_provenance(out)
    assert [c["camera"] for c in provenance["cameras"]] == [FRONT, LEFT]
    assert provenance["map"]["keyframes"] == 10
    # the recording shows each camera's keyframes in its own view, posed apart
    views = {v.name: v.origin for v in _views(rrd)}
    assert views[f"keyframe: {FRONT}"] == "world/cameras/robot_cam_front/image"
    assert views[f"keyframe: {LEFT}"] == "world/cameras/robot_cam_left/image"
    entities = set(_rows(rrd, blueprint=False))
    assert {"/world/cameras/robot_cam_front/image/rgb", "/world/cameras/robot_cam_left"} <= entities


def test_skip_counts_name_their_camera_when_several_share_the_report(left_without_tf):
    log = left_without_tf
    reader = FrameReader(log, ReaderOptions(camera="all"))
    list(reader)
    assert reader.report.skipped == {f"{LEFT}: no TF path": 5}
    alone = FrameReader(log, ReaderOptions(camera=FRONT, stride=2))
    list(alone)
    assert alone.report.skipped == {}  # one camera: reasons as ever, stride is no skip


def test_max_frames_per_camera_and_a_finished_camera_buffers_nothing(rig):
    reader = FrameReader(rig, ReaderOptions(camera="all", max_frames=2))
    frames = list(reader)
    assert sorted(f.camera for f in frames) == [FRONT, FRONT, LEFT, LEFT]


def test_one_pose_for_every_camera_is_refused(rig):
    with pytest.raises(UsageError, match="`camera_frame` names one camera's frame; `camera='all'` reads 2"):
        FrameReader(rig, ReaderOptions(camera="all", camera_frame="base_link"))


def test_a_camera_that_fails_is_retired_and_the_others_read_on(tmp_path):
    """cam_left's registered depth claims another frame and has no camera info to reproject with."""
    from tests._drivers import LAYOUTS, Stream

    LAYOUTS["rig-broken"] = [
        Stream(s.topic, s.encoding, "cam_left_depth_optical_frame", s.value)
        if s.topic == f"{LEFT}/aligned_depth_to_color/image_raw"
        else s
        for s in LAYOUTS["rig"]
        if not s.topic.startswith(f"{LEFT}/aligned_depth_to_color/camera_info")
        and not s.topic.startswith(f"{LEFT}/depth/")
    ]
    log = write_driver_log(tmp_path / "rig", "rig-broken")
    reader = FrameReader(log, ReaderOptions(camera="all"))
    frames = list(reader)
    assert {f.camera for f in frames} == {FRONT} and len(frames) == 5
    (stopped,) = [w for w in reader.report.warnings if " stopped: " in w]
    assert stopped.startswith(f"camera {LEFT} ({LEFT}/color/image_raw) stopped: ")
    assert "no camera info of its own to reproject it with" in stopped


def test_frames_of_several_cameras_come_in_colour_log_time_order(tmp_path):
    from otas_logs.sample import SampleOptions, write_sample_bag

    log = write_sample_bag(
        tmp_path / "two.mcap", SampleOptions(frames=6, width=64, height=48, cameras=2)
    ).path
    frames = list(FrameReader(log, ReaderOptions(camera="all")))
    times = [f.rgb_log_time_ns for f in frames]
    assert len(frames) == 12 and times == sorted(times)

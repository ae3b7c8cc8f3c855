"""The sample bag: what a ROS 2 robot would record, with geometry consistent to the millimetre."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from otas_logs.geometry import backproject_depth
from otas_logs.sample import SampleOptions, SampleRig, write_sample_bag
from otas_logs.sample.scene import SEMANTIC_CLASSES
from tests._bagdata import interior, read_bag
from tests.conftest import SMALL

ROAD, GRASS, TREE, ROCK, WATER = 1, 2, 3, 4, 5


@pytest.fixture(scope="module")
def bag(sample_bag: Path):
    return read_bag(sample_bag)


def _world_points(bag, depth_stamp: int) -> np.ndarray:
    depth_m = bag.depth_mm[depth_stamp].astype(np.float64) / 1000.0
    depth_m[depth_m == 0] = np.nan
    t = bag.world_from_camera(depth_stamp)
    return backproject_depth(depth_m, bag.intrinsics) @ t[:3, :3].T + t[:3, 3]


def _pairs(bag) -> list[tuple[int, int]]:
    """(colour stamp, depth stamp) of each frame."""
    return list(zip(sorted(bag.semantic), sorted(bag.depth_mm), strict=True))


def test_topics_types_and_counts(bag):
    assert bag.types == {
        "/camera/color/image_raw": "sensor_msgs/msg/Image",
        "/camera/aligned_depth_to_color/image_raw": "sensor_msgs/msg/Image",
        "/camera/color/camera_info": "sensor_msgs/msg/CameraInfo",
        "/ground_truth/semantic": "sensor_msgs/msg/Image",
        "/tf": "tf2_msgs/msg/TFMessage",
        "/tf_static": "tf2_msgs/msg/TFMessage",
        "/odom": "nav_msgs/msg/Odometry",
    }
    assert len(bag.rgb) == len(bag.depth_mm) == len(bag.semantic) == SMALL.frames
    assert bag.frame_ids == {"camera_color_optical_frame", "odom"}
    assert set(bag.static) == {("base_link", "camera_link"), ("camera_link", "camera_color_optical_frame")}
    rgb = next(iter(bag.rgb.values()))
    assert rgb.shape == (SMALL.height, SMALL.width, 3) and rgb.std() > 10  # textured, not flat


def test_timing_is_realistic(bag):
    colour = sorted(bag.rgb)
    assert np.allclose(np.diff(colour), 1e9 / SMALL.rate_hz, atol=1)
    offsets = np.array(sorted(bag.depth_mm)) - np.array(colour)
    assert np.all((offsets < -2_000_000) & (offsets > -4_000_000)), "depth a few ms before colour"
    tf_stamps = sorted(s for s, _ in bag.odom)
    assert np.allclose(np.diff(tf_stamps), 20_000_000), "50 Hz TF"
    assert tf_stamps[0] < min(bag.depth_mm) and tf_stamps[-1] > max(colour)
    for topic, pairs in bag.log_times.items():
        if topic != "/tf_static":
            assert all(log > stamp for log, stamp in pairs), f"{topic}: log time after header stamp"
            assert all(log - stamp < 50_000_000 for log, stamp in pairs), topic


def test_messages_are_in_log_time_order(sample_bag):
    with open(sample_bag, "rb") as stream:
        times = [m.log_time for _, _, m in make_reader(stream).iter_messages(log_time_order=False)]
    assert times == sorted(times)


def test_intrinsics_and_metadata(bag):
    intr = bag.intrinsics
    assert (intr.width, intr.height) == (SMALL.width, SMALL.height)
    assert intr.fx == pytest.approx(SMALL.width / (2 * np.tan(np.deg2rad(35))))
    names = bag.metadata["semantic_classes"]
    assert names == {str(c.class_id): c.name for c in SEMANTIC_CLASSES}
    assert names["0"] == "sky" and names["5"] == "water"
    assert bag.metadata["otas_sample"]["seed"] == str(SMALL.seed)


def test_every_class_appears(bag):
    seen = set(np.unique(np.stack(list(bag.semantic.values()))))
    assert seen == {0, ROAD, GRASS, TREE, ROCK, WATER}


def test_ground_backprojects_to_height_zero(bag):
    for colour_stamp, depth_stamp in _pairs(bag):
        labels = bag.semantic[colour_stamp]
        ground = interior(np.isin(labels, (ROAD, GRASS, WATER)))
        points = _world_points(bag, depth_stamp)[ground]
        points = points[np.isfinite(points[:, 2])]
        assert len(points) > 1000
        # millimetre depth quantisation is the only error left
        assert np.abs(points[:, 2]).max() < 0.01
        # the colour frame's pose is 3 ms away: still within a few centimetres
        t = bag.world_from_camera(colour_stamp)
        depth_m = bag.depth_mm[depth_stamp] / 1000.0
        cam = backproject_depth(np.where(depth_m > 0, depth_m, np.nan), bag.intrinsics)[ground]
        z = (cam @ t[:3, :3].T + t[:3, 3])[:, 2]
        assert np.nanmax(np.abs(z)) < 0.05


def _tree_surface_distance(points: np.ndarray, tree: dict) -> np.ndarray:
    canopy = np.array([tree["x_m"], tree["y_m"], tree["trunk_height_m"]])
    to_canopy = np.abs(np.linalg.norm(points - canopy, axis=1) - tree["canopy_radius_m"])
    radial = np.hypot(points[:, 0] - tree["x_m"], points[:, 1] - tree["y_m"])
    on_trunk = (points[:, 2] > -0.01) & (points[:, 2] < tree["trunk_height_m"] + 0.01)
    to_trunk = np.where(on_trunk, np.abs(radial - tree["trunk_radius_m"]), np.inf)
    return np.minimum(to_canopy, to_trunk)


def test_trees_stay_put_across_frames(bag):
    """Each frame's tree pixels land on the surface of one of the world's trees, the same ones."""
    trees = bag.scene["trees"]
    seen_by: dict[int, set[int]] = {}
    for i, (colour_stamp, depth_stamp) in enumerate(_pairs(bag)):
        mask = interior(bag.semantic[colour_stamp] == TREE)
        points = _world_points(bag, depth_stamp)[mask]
        points = points[np.isfinite(points[:, 0])]
        distances = np.stack([_tree_surface_distance(points, t) for t in trees])
        nearest = distances.argmin(axis=0)
        assert distances.min(axis=0).max() < 0.01, f"frame {i}: a tree pixel off every tree surface"
        for tree_index in np.unique(nearest):
            if np.sum(nearest == tree_index) >= 20:
                seen_by.setdefault(int(tree_index), set()).add(i)
    assert max(len(frames) for frames in seen_by.values()) == SMALL.frames, "one tree seen in every frame"


def test_depth_is_zero_where_invalid(bag):
    for colour_stamp, depth_stamp in _pairs(bag):
        depth = bag.depth_mm[depth_stamp]
        sky = interior(bag.semantic[colour_stamp] == 0)
        assert np.all(depth[sky] == 0)
        assert depth.max() <= 20_000
        assert np.mean(depth > 0) > 0.3


def test_frames_render_from_the_published_tf(bag):
    """Re-rendering at each stamp from the TF read back gives the published depth exactly."""
    rig = SampleRig.build(SMALL)
    for colour_stamp, depth_stamp in _pairs(bag)[::5]:
        np.testing.assert_allclose(
            bag.world_from_camera(depth_stamp), rig.world_from_camera(depth_stamp), atol=1e-12
        )
        view = rig.render(depth_stamp, with_color=False)
        expected = np.where(
            np.isfinite(view.depth_m) & (view.depth_m <= 20.0), np.round(view.depth_m * 1000), 0
        )
        np.testing.assert_array_equal(bag.depth_mm[depth_stamp], expected)
        labels = rig.render(colour_stamp, with_color=False).class_id
        np.testing.assert_array_equal(bag.semantic[colour_stamp], labels)


def test_poses_turn_pitch_and_roll(bag):
    rotations = np.stack([bag.world_from_camera(s)[:3, :3] for s in sorted(bag.rgb)])
    forward = rotations[:, :, 2]  # optical z in the world
    yaw = np.arctan2(forward[:, 1], forward[:, 0])
    pitch = np.arcsin(-forward[:, 2])
    assert np.ptp(yaw) > 0.01 and np.ptp(pitch) > 0.005
    right = rotations[:, :, 0]
    assert np.ptp(right[:, 2]) > 0.005, "some roll"


def test_rosbags_reads_the_bag(sample_bag):
    with AnyReader([sample_bag]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts["/camera/color/image_raw"] == SMALL.frames
        assert counts["/tf_static"] == 1
        decoded = 0
        for connection, _t, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            decoded += 1
            if connection.topic == "/camera/aligned_depth_to_color/image_raw":
                assert msg.data.dtype == np.uint8 and msg.encoding == "16UC1"
        assert decoded == sum(counts.values())
        qos = next(c for c in reader.connections if c.topic == "/tf_static").ext.offered_qos_profiles
        assert qos[0].durability.name == "TRANSIENT_LOCAL"


def test_compressed_variant_matches_raw(bag, sample_bag_compressed):
    jpeg = read_bag(sample_bag_compressed)
    assert "/camera/color/image_raw/compressed" in jpeg.types
    assert "/camera/color/image_raw" not in jpeg.types
    assert sorted(jpeg.rgb) == sorted(bag.rgb)
    for stamp, raw in bag.rgb.items():
        error = np.abs(jpeg.rgb[stamp].astype(int) - raw.astype(int)).mean()
        assert error < 8.0
    for stamp, depth in bag.depth_mm.items():
        np.testing.assert_array_equal(jpeg.depth_mm[stamp], depth)


def test_seed_fixes_the_content(tmp_path, bag):
    options = SampleOptions(frames=2, width=64, height=48, seed=SMALL.seed)
    a = read_bag(write_sample_bag(tmp_path / "a.mcap", options).path)
    b = read_bag(write_sample_bag(tmp_path / "b.mcap", options).path)
    c = read_bag(
        write_sample_bag(tmp_path / "c.mcap", SampleOptions(frames=2, width=64, height=48, seed=99)).path
    )
    for stamp in a.rgb:
        np.testing.assert_array_equal(a.rgb[stamp], b.rgb[stamp])
    assert a.scene == b.scene and a.scene != c.scene
    assert any(not np.array_equal(a.rgb[s], c.rgb[s]) for s in a.rgb)


def test_a_second_camera_sees_the_scene_from_its_own_mount(tmp_path):
    from dataclasses import replace

    from otas_logs.errors import UsageError
    from otas_logs.frames import FrameReader, ReaderOptions

    options = SampleOptions(frames=3, width=64, height=48, seed=SMALL.seed, cameras=2)
    two = write_sample_bag(tmp_path / "two.mcap", options).path
    one = write_sample_bag(tmp_path / "one.mcap", replace(options, cameras=1)).path

    def messages(path):
        with open(path, "rb") as f:
            return {(c.topic, m.log_time, bytes(m.data)) for _, c, m in make_reader(f).iter_messages()}

    # the first camera (and the drive) is recorded as without the second; only /tf_static grows
    first = {m for m in messages(one) if m[0] != "/tf_static"}
    assert first <= messages(two)
    extra = {m[0] for m in messages(two) - first}
    assert extra == {
        "/tf_static",
        "/camera_left/color/image_raw",
        "/camera_left/aligned_depth_to_color/image_raw",
        "/camera_left/color/camera_info",
        "/camera_left/ground_truth/semantic",
    }
    rig = SampleRig.build(options)
    reader = FrameReader(two, ReaderOptions(camera="all"))
    assert [c.camera for c in reader.cameras] == ["/camera", "/camera_left"]
    left = [f for f in reader if f.camera == "/camera_left"]
    truth = read_bag(two)
    assert len(left) == 3
    for i, frame in enumerate(left):
        assert frame.frame_id == "camera_left_color_optical_frame" and frame.stamp_ns == rig.color_stamp_ns(i)
        pose = rig.world_from_camera(frame.stamp_ns, camera=1)
        np.testing.assert_allclose(frame.world_from_camera, pose, atol=1e-6)
        assert not np.allclose(pose[:3, :3], rig.world_from_camera(frame.stamp_ns)[:3, :3], atol=0.1)
        # ground pixels of its own depth land on the ground plane through its own pose
        depth = frame.depth_m.astype(np.float64)
        points = backproject_depth(depth, frame.intrinsics) @ frame.world_from_camera[:3, :3].T
        points += frame.world_from_camera[:3, 3]
        semantic = _left_semantic(two, frame.stamp_ns)
        ground = interior((semantic == ROAD) | (semantic == GRASS)) & np.isfinite(depth)
        assert ground.sum() > 100 and np.abs(points[ground][:, 2]).max() < 0.01
    assert truth.types["/camera_left/ground_truth/semantic"] == "sensor_msgs/msg/Image"
    with pytest.raises(UsageError, match="`cameras` 4: the sample has 1 to 3 cameras"):
        SampleOptions(cameras=4)


def _left_semantic(path: Path, stamp_ns: int) -> np.ndarray:
    with AnyReader([path]) as reader:
        connections = [c for c in reader.connections if c.topic == "/camera_left/ground_truth/semantic"]
        for connection, _, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            if msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec == stamp_ns:
                return msg.data.reshape(msg.height, msg.width)
    raise AssertionError(f"no ground truth at {stamp_ns}")

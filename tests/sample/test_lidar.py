"""The sample's spinning LiDAR: Velodyne's layout, per-point times, exact geometry and ground truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from otas_logs.frames.scans import ScanReader
from otas_logs.geometry.transforms import RigidTransform
from otas_logs.sample import SampleOptions, write_sample_bag
from otas_logs.sample.lidar import LIDAR_TOPIC, TRUTH_TOPIC
from tests._bagdata import read_bag
from tests.conftest import SMALL

ROAD, GRASS, TREE, ROCK, WATER = 1, 2, 3, 4, 5
_TYPES = {2: "u1", 4: "<u2", 6: "<u4", 7: "<f4"}


def _clouds(path: Path) -> dict[str, dict[int, np.ndarray]]:
    """Every PointCloud2 by topic and stamp, decoded with mcap_ros2 and numpy alone."""
    out: dict[str, dict[int, np.ndarray]] = {}
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _, channel, _, msg in reader.iter_decoded_messages(topics=[LIDAR_TOPIC, TRUTH_TOPIC]):
            dtype = np.dtype(
                {
                    "names": [f.name for f in msg.fields],
                    "formats": [_TYPES[f.datatype] for f in msg.fields],
                    "offsets": [f.offset for f in msg.fields],
                    "itemsize": msg.point_step,
                }
            )
            assert (
                msg.height == 1
                and msg.row_step == msg.width * msg.point_step
                and msg.header.frame_id == "velodyne"
            )
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            out.setdefault(channel.topic, {})[stamp] = np.frombuffer(bytes(msg.data), dtype)
    return out


@pytest.fixture(scope="module")
def clouds(sample_lidar_bag):
    return _clouds(sample_lidar_bag)


def test_scans_are_published_as_the_velodyne_driver_does(clouds):
    scans = clouds[LIDAR_TOPIC]
    assert len(scans) == 11  # every 100 ms from 23 ms after the first frame, within the 12 frames
    first = next(iter(scans.values()))
    assert first.dtype.names == ("x", "y", "z", "intensity", "ring", "time")
    assert first.dtype.itemsize == 22  # packed, as velodyne_pointcloud's XYZIRT container
    assert set(np.unique(first["ring"])) == set(range(16))
    assert 0.0 <= first["time"].min() and first["time"].max() < 0.1  # one 10 Hz revolution
    stamps = sorted(scans)
    assert set(np.diff(stamps)) == {100_000_000}


def test_every_point_has_its_ground_truth_class_in_the_same_order(clouds):
    for stamp, scan in clouds[LIDAR_TOPIC].items():
        truth = clouds[TRUTH_TOPIC][stamp]
        assert len(truth) == len(scan) > 5000
        np.testing.assert_array_equal(truth["x"], scan["x"])
        assert set(np.unique(truth["label"])) <= {ROAD, GRASS, TREE, ROCK, WATER}  # no sky: no return
    counts = np.bincount(np.concatenate([t["label"] for t in clouds[TRUTH_TOPIC].values()]), minlength=6)
    assert (counts[[ROAD, GRASS, TREE]] > 1000).all() and counts[ROCK] > 0


def test_scans_are_logged_after_their_revolution_and_in_log_time_order(sample_lidar_bag):
    bag = read_bag(sample_lidar_bag)
    logged = bag.log_times[LIDAR_TOPIC]
    assert all(100_000_000 < log - stamp < 110_000_000 for log, stamp in logged)
    with open(sample_lidar_bag, "rb") as stream:
        times = [m.log_time for _, _, m in make_reader(stream).iter_messages(log_time_order=False)]
    assert times == sorted(times)


def test_deskewed_points_lie_exactly_on_the_scene(sample_lidar_bag, clouds):
    """Moving each point with the published TF at its own time puts ground points on z = 0
    (within the 1 cm range noise); moving the whole scan with the pose at its stamp does not."""
    bag = read_bag(sample_lidar_bag)
    series, mount = bag.series(), bag.static[("base_link", "velodyne")]
    for scan in ScanReader(sample_lidar_bag, [LIDAR_TOPIC]):
        labels = clouds[TRUTH_TOPIC][scan.stamp_ns]["label"]
        ground = np.isin(labels, (ROAD, GRASS, WATER))
        assert scan.deskewed and scan.world_frame == "odom"
        assert np.abs(scan.points_world_m[ground, 2]).max() < 0.03
        at_stamp = series.at(scan.stamp_ns).compose(mount).matrix()
        np.testing.assert_allclose(scan.world_from_lidar, at_stamp, atol=1e-9)
        rigid = scan.cloud.xyz_m.astype(np.float64) @ at_stamp[:3, :3].T + at_stamp[:3, 3]
        moved = np.linalg.norm(rigid - scan.points_world_m, axis=1)
        assert moved.max() > 0.1  # 1.5 m/s over a 100 ms revolution


def test_the_cameras_messages_do_not_change_with_the_lidar(tmp_path, sample_bag, sample_lidar_bag):
    plain, lidar = read_bag(sample_bag), read_bag(sample_lidar_bag)
    assert plain.rgb.keys() == lidar.rgb.keys()
    for stamp in plain.rgb:
        np.testing.assert_array_equal(plain.rgb[stamp], lidar.rgb[stamp])
    assert plain.log_times["/camera/color/image_raw"] == lidar.log_times["/camera/color/image_raw"]
    assert lidar.static[("base_link", "velodyne")] == RigidTransform((0.1, 0.0, 1.55), (0.0, 0.0, 0.0, 1.0))
    assert lidar.metadata["otas_sample"]["lidar_truth_topic"] == TRUTH_TOPIC


def test_the_seed_fixes_the_scans(tmp_path, clouds):
    again = tmp_path / "again.mcap"
    write_sample_bag(again, SampleOptions(**{**SMALL.__dict__, "lidar": True}))
    second = _clouds(again)
    for stamp, scan in clouds[LIDAR_TOPIC].items():
        assert scan.tobytes() == second[LIDAR_TOPIC][stamp].tobytes()

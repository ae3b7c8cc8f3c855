"""A recording split over several files gives the frames of the whole recording, in time order:
ROS 1 split bags, several MCAP files, and rosbag2 folders with several storage files."""

from __future__ import annotations

import numpy as np
import pytest

from otas_logs.frames import FrameReader, ReaderOptions
from tests.frames.conftest import assert_same_frames


@pytest.mark.parametrize("fixture", ["split_noetic_bags", "split_mcaps"])
def test_split_parts_named_in_any_order_read_as_the_whole_recording(fixture, sample_bag, request):
    parts = request.getfixturevalue(fixture)
    assert len(parts) == 3
    whole = list(FrameReader(sample_bag))
    assert_same_frames(list(FrameReader([parts[1], parts[2], parts[0]])), whole)


def test_later_parts_see_the_static_transforms_of_the_first(split_noetic_bags, sample_bag):
    """rosbag record --split records latched /tf_static once, in the first part: poses of frames in
    later parts need it (camera mount on the robot)."""
    from otas_logs.sources import inspect_log

    assert "/tf_static" not in {t.topic for t in inspect_log(split_noetic_bags[2]).topics}
    options = ReaderOptions(start_s=1.0)  # frames of the last part only
    ours = list(FrameReader(split_noetic_bags, options))
    expected = list(FrameReader(sample_bag, options))
    assert ours and all(f.world_from_camera is not None for f in ours)
    for a, b in zip(ours, expected, strict=True):
        np.testing.assert_allclose(a.world_from_camera, b.world_from_camera, atol=1e-9)


@pytest.mark.parametrize("fixture", ["split_db3_folder", "split_mcap_folder"])
def test_a_rosbag2_folder_with_several_storage_files_is_one_log(fixture, sample_bag, request):
    folder = request.getfixturevalue(fixture)
    assert len([p for p in folder.iterdir() if p.name != "metadata.yaml"]) == 3
    assert_same_frames(list(FrameReader(folder)), list(FrameReader(sample_bag)))


def test_errors_about_a_split_log_name_its_parts(split_mcaps):
    from otas_logs.errors import UsageError

    with pytest.raises(
        UsageError, match=r"run_0\.mcap \+ .*run_1\.mcap \+ .*run_2\.mcap: `rgb_topic` '/nope'"
    ):
        FrameReader(split_mcaps, ReaderOptions(rgb_topic="/nope"))

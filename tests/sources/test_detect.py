from __future__ import annotations

import pytest

from otas_logs.errors import InputLogError, InputNotFoundError
from otas_logs.sources.detect import LogFormat, detect_log_format


def test_formats_are_recognised_by_content(sample_bag, sample_ros1_bag, sample_db3_folder, tmp_path):
    assert detect_log_format(sample_bag) is LogFormat.MCAP
    renamed = tmp_path / "recording.bag"  # a misleading extension does not matter
    renamed.write_bytes(sample_bag.read_bytes())
    assert detect_log_format(renamed) is LogFormat.MCAP
    assert detect_log_format(sample_ros1_bag) is LogFormat.ROSBAG1
    assert detect_log_format(sample_db3_folder) is LogFormat.ROSBAG2_FOLDER
    db3 = next(sample_db3_folder.glob("*.db3"))
    assert detect_log_format(db3) is LogFormat.ROSBAG2_SQLITE


def test_bad_paths_name_the_path(tmp_path):
    with pytest.raises(InputNotFoundError, match=r"missing\.mcap: no such file"):
        detect_log_format(tmp_path / "missing.mcap")
    empty = tmp_path / "empty.mcap"
    empty.touch()
    with pytest.raises(InputLogError, match=r"empty\.mcap: empty file"):
        detect_log_format(empty)
    text = tmp_path / "notes.mcap"
    text.write_text("hello, world")
    with pytest.raises(InputLogError, match=r"notes\.mcap: not an MCAP file or ROS bag"):
        detect_log_format(text)
    stub = tmp_path / "stub.mcap"
    stub.write_bytes(b"\x89MCA")
    with pytest.raises(InputLogError, match="truncated MCAP"):
        detect_log_format(stub)
    with pytest.raises(InputLogError, match="not a rosbag2 bag"):
        detect_log_format(tmp_path)

from __future__ import annotations

import os
from pathlib import Path

import pytest

from otas_logs.cli import main
from otas_logs.errors import InputLogError, InputNotFoundError
from otas_logs.sources.detect import LogFormat, detect_log_format
from otas_logs.sources.log_input import as_log_input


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


def test_what_is_not_a_file_or_folder_is_named_and_never_read(tmp_path):
    fifo = tmp_path / "pipe.mcap"
    os.mkfifo(fifo)  # opening it would wait for a writer forever
    with pytest.raises(InputLogError, match=r"pipe\.mcap: a FIFO \(named pipe\), not a log file"):
        detect_log_format(fifo)
    with pytest.raises(InputLogError, match="/dev/null: a character device, not a log file"):
        detect_log_format(Path("/dev/null"))


def test_symlinks_that_lead_nowhere_say_so(tmp_path):
    loop = tmp_path / "loop.mcap"
    loop.symlink_to(tmp_path / "back.mcap")
    (tmp_path / "back.mcap").symlink_to(loop)
    with pytest.raises(InputLogError, match=r"loop\.mcap: a symlink loop"):
        detect_log_format(loop)
    with pytest.raises(InputLogError, match=r"loop\.mcap: a symlink loop"):
        as_log_input([loop])  # resolving the parts must not fail first
    broken = tmp_path / "broken.mcap"
    broken.symlink_to(tmp_path / "gone.mcap")
    with pytest.raises(InputNotFoundError, match=r"broken\.mcap: a broken symlink \(to .*gone\.mcap\)"):
        detect_log_format(broken)


@pytest.mark.parametrize("command", ["info", "prompt"])
def test_the_cli_refuses_a_fifo_in_one_line(tmp_path, capsys, command):
    fifo = tmp_path / "pipe.mcap"
    os.mkfifo(fifo)
    extra = ["-o", str(tmp_path / "out.mcap"), "--prompt", "x"] if command == "prompt" else []
    assert main([command, str(fifo), *extra]) == 1
    assert capsys.readouterr().err == f"error: {fifo}: a FIFO (named pipe), not a log file\n"

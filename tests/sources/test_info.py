from __future__ import annotations

import json
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, IndexType, Writer

from otas_logs.cli import main
from otas_logs.errors import InputLogError
from otas_logs.sources import format_summary, inspect_log
from tests._bagdata import copy_channels
from tests.conftest import SMALL

COLOR = "/camera/color/image_raw"
DEPTH = "/camera/aligned_depth_to_color/image_raw"


def _counts(summary) -> dict[str, int]:
    return {t.topic: t.count for t in summary.topics}


def test_indexed_sample_bag(sample_bag):
    summary = inspect_log(sample_bag)
    assert summary.format == "mcap" and summary.profile == "ros2" and summary.indexed
    assert summary.warnings == ()
    counts = _counts(summary)
    assert counts[COLOR] == counts[DEPTH] == counts["/ground_truth/semantic"] == SMALL.frames
    assert counts["/tf_static"] == 1
    assert summary.message_count == sum(counts.values())
    rates = {t.topic: t.rate_hz for t in summary.topics}
    assert rates[COLOR] == pytest.approx(SMALL.rate_hz, rel=0.05)  # log times carry latency jitter
    assert rates["/tf"] == pytest.approx(50.0, rel=0.02)
    assert rates["/tf_static"] is None
    c = summary.candidates
    assert c.rgb == (COLOR,) and c.depth == (DEPTH,)
    assert c.camera_info == ("/camera/color/camera_info",) and c.pose == ("/tf", "/odom")
    assert summary.attachments == ("ground_truth/scene.json",)
    assert set(summary.metadata) == {"semantic_classes", "otas_sample"}


def test_index_and_stream_agree(sample_bag, tmp_path):
    """The fast index path gives exactly what reading every message gives."""
    unindexed = tmp_path / "unindexed.mcap"
    _rewrite(sample_bag, unindexed, index_types=IndexType.NONE, use_summary=False)
    fast, slow = inspect_log(sample_bag), inspect_log(unindexed)
    assert not slow.indexed and "read by streaming the whole file" in slow.warnings[0]
    assert [(t.topic, t.type, t.count, t.first_ns, t.last_ns) for t in fast.topics] == [
        (t.topic, t.type, t.count, t.first_ns, t.last_ns) for t in slow.topics
    ]
    assert (fast.start_ns, fast.end_ns, fast.message_count) == (
        slow.start_ns,
        slow.end_ns,
        slow.message_count,
    )


def _rewrite(
    src: Path, dst: Path, *, index_types: IndexType, use_summary: bool, chunk_size: int = 1 << 20
) -> None:
    with open(src, "rb") as stream, open(dst, "wb") as out:
        reader = make_reader(stream)
        summary = reader.get_summary()
        writer = Writer(
            out,
            chunk_size=chunk_size,
            compression=CompressionType.NONE,
            index_types=index_types,
            use_statistics=use_summary,
            use_summary_offsets=use_summary,
            repeat_channels=use_summary,
            repeat_schemas=use_summary,
        )
        writer.start(profile="ros2", library="test")
        channel_ids = copy_channels(summary, writer)
        for _schema, channel, message in reader.iter_messages():
            writer.add_message(channel_ids[channel.id], message.log_time, message.data, message.publish_time)
        writer.finish()


def test_truncated_file_reports_what_was_recovered(sample_bag, tmp_path):
    rechunked = tmp_path / "small_chunks.mcap"
    _rewrite(sample_bag, rechunked, index_types=IndexType.ALL, use_summary=True, chunk_size=64 * 1024)
    data = rechunked.read_bytes()
    truncated = tmp_path / "crashed.mcap"
    truncated.write_bytes(data[: len(data) * 2 // 3])
    summary = inspect_log(truncated)
    total = inspect_log(rechunked).message_count
    assert not summary.indexed
    assert 0 < summary.message_count < total
    (warning,) = summary.warnings
    assert "truncated" in warning and f"{summary.message_count} complete messages recovered" in warning


def test_schemaless_channels_attachments_and_metadata(tmp_path):
    path = tmp_path / "odd.mcap"
    with open(path, "wb") as out:
        writer = Writer(out)
        writer.start(profile="", library="test")
        channel = writer.register_channel("/events", "json", 0)
        for i in range(5):
            writer.add_message(
                channel, log_time=1000 + i * 500_000_000, data=b'{"n": %d}' % i, publish_time=0
            )
        writer.add_attachment(
            create_time=0, log_time=0, name="calib.yaml", media_type="text/yaml", data=b"k: 1"
        )
        writer.add_metadata("robot", {"name": "rover"})
        writer.finish()
    summary = inspect_log(path)
    (topic,) = summary.topics
    assert (topic.topic, topic.type, topic.count, topic.message_encoding) == ("/events", "", 5, "json")
    assert topic.rate_hz == pytest.approx(2.0)
    assert summary.profile == "" and summary.attachments == ("calib.yaml",) and summary.metadata == ("robot",)
    assert "(no schema)" in format_summary(summary)


def test_metadata_only_file(tmp_path):
    path = tmp_path / "meta.mcap"
    with open(path, "wb") as out:
        writer = Writer(out)
        writer.start(profile="ros2", library="test")
        writer.add_metadata("robot", {"name": "rover"})
        writer.finish()
    summary = inspect_log(path)
    assert summary.message_count == 0 and summary.topics == () and summary.start_ns is None
    assert summary.metadata == ("robot",)
    assert "messages:  0" in format_summary(summary)


def test_ros1_and_ros2_bags_match_the_mcap(
    sample_bag, sample_ros1_bag, sample_db3_folder, sample_mcap_folder
):
    reference = _counts(inspect_log(sample_bag))
    ros1 = inspect_log(sample_ros1_bag)
    assert ros1.format == "rosbag1" and ros1.profile == "ros1"
    assert _counts(ros1) == reference
    assert {t.type for t in ros1.topics} >= {"sensor_msgs/msg/Image", "tf2_msgs/msg/TFMessage"}
    for bag in (sample_db3_folder, next(sample_db3_folder.glob("*.db3")), sample_mcap_folder):
        ros2 = inspect_log(bag)
        assert ros2.profile == "ros2" and _counts(ros2) == reference, bag
        assert ros2.candidates.rgb == (COLOR,)
    assert inspect_log(sample_db3_folder).format == "rosbag2"
    assert inspect_log(next(sample_db3_folder.glob("*.db3"))).format == "rosbag2-sqlite3"


def test_corrupt_ros1_bag_is_a_clear_error(sample_ros1_bag, tmp_path):
    broken = tmp_path / "broken.bag"
    broken.write_bytes(sample_ros1_bag.read_bytes()[:4096])
    with pytest.raises(InputLogError, match=r"broken\.bag"):
        inspect_log(broken)


def test_cli_json_has_the_documented_keys(sample_bag, capsys):
    assert main(["info", str(sample_bag), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    for key in (
        "format",
        "profile",
        "message_count",
        "start_ns",
        "end_ns",
        "topics",
        "candidates",
        "warnings",
    ):
        assert key in report
    assert set(report["topics"][0]) >= {"topic", "type", "count", "rate_hz"}
    assert set(report["candidates"]) == {"rgb", "depth", "camera_info", "pose"}
    assert report["candidates"]["rgb"] == [COLOR]


def test_cli_text_report(sample_bag, capsys):
    assert main(["info", str(sample_bag)]) == 0
    out = capsys.readouterr().out
    assert COLOR in out and "sensor_msgs/msg/Image" in out and " Hz" in out
    assert "cameras:\n  /camera\n    colour:      /camera/color/image_raw" in out and "poses:     /tf" in out


def test_cli_summarises_split_parts_as_one_log(split_noetic_bags, sample_bag, capsys):
    assert main(["info", *map(str, reversed(split_noetic_bags))]) == 0
    out = capsys.readouterr().out
    assert "parts:     3 files read as one log" in out
    assert f"messages:  {inspect_log(sample_bag).message_count} over" in out
    assert main(["info", *map(str, split_noetic_bags), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["parts"] == [str(p) for p in split_noetic_bags]
    assert report["format"] == "rosbag1" and report["candidates"]["rgb"] == [COLOR]


def test_cli_refuses_parts_of_different_formats_in_one_line(split_noetic_bags, sample_bag, capsys):
    assert main(["info", str(split_noetic_bags[0]), str(sample_bag)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "sample.mcap: mcap, but" in err[0] and "must share a format" in err[0]


@pytest.mark.parametrize(
    ("content", "code", "message"),
    [
        (None, 2, "no such file or directory"),
        (b"", 1, "empty file"),
        (b"not a log at all", 1, "not an MCAP file or ROS bag"),
    ],
)
def test_cli_bad_inputs_give_one_line(tmp_path, capsys, content, code, message):
    path = tmp_path / "input.mcap"
    if content is not None:
        path.write_bytes(content)
    assert main(["info", str(path)]) == code
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and message in err[0] and str(path) in err[0]


def test_cli_truncated_file_warns_and_succeeds(sample_bag, tmp_path, capsys):
    data = sample_bag.read_bytes()
    path = tmp_path / "cut.mcap"
    path.write_bytes(data[: len(data) - 100])
    assert main(["info", str(path), "--json"]) == 0
    captured = capsys.readouterr()
    report = json.loads(captured.out)
    assert report["warnings"] and "complete messages recovered" in report["warnings"][0]
    assert "warning:" in captured.err


def test_cli_bad_rosbag2_metadata_is_one_line(sample_db3_folder, tmp_path, capsys):
    import shutil

    from otas_logs.sources.messages import open_message_stream

    folder = tmp_path / "bag"
    shutil.copytree(sample_db3_folder, folder)
    (folder / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  version: [5,\n  storage: {\n")
    assert main(["info", str(folder)]) == 1
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith(f"error: {folder}: cannot be read as rosbag2")
    with pytest.raises(InputLogError, match="cannot be read as rosbag2") as caught:
        list(open_message_stream(folder, [COLOR]))
    assert "\n" not in str(caught.value)


def test_names_from_the_log_cannot_drive_the_terminal(tmp_path, capsys):
    path = tmp_path / "hostile.mcap"
    with open(path, "wb") as out:
        writer = Writer(out)
        writer.start(profile="", library="test\x1b[2J")
        channel = writer.register_channel("/cam\x1b[31m\x1b]0;title\x07", "json", 0)
        writer.add_message(channel, log_time=1000, data=b"{}", publish_time=0)
        writer.add_attachment(create_time=0, log_time=0, name="a\x1b[8mhidden", media_type="x", data=b"")
        writer.add_metadata("m\u202eta", {"k": "v"})
        writer.finish()
    assert main(["info", str(path)]) == 0
    text = capsys.readouterr().out
    assert "\x1b" not in text and "\x07" not in text and "\u202e" not in text
    assert "/cam\\x1b[31m\\x1b]0;title\\x07" in text and "test\\x1b[2J" in text
    assert "attachments: a\\x1b[8mhidden" in text and "metadata:  m\\u202eta" in text
    assert main(["info", str(path), "--json"]) == 0  # JSON escapes them itself, and keeps the names
    topics = json.loads(capsys.readouterr().out)["topics"]
    assert [t["topic"] for t in topics] == ["/cam\x1b[31m\x1b]0;title\x07"]

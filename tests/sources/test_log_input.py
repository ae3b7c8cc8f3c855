"""A recording split over several files is one log: parts in time order, merged message streams,
one summary, one set of extras; parts that cannot belong together are refused in one line."""

from __future__ import annotations

import pytest

from otas_logs.errors import InputLogError, InputNotFoundError, SchemaError, UsageError
from otas_logs.sources import inspect_log
from otas_logs.sources.log_input import as_log_input, merge_in_time
from otas_logs.sources.raw_messages import iter_raw_messages, mcap_extras
from otas_logs.sources.summary import LogSummary, TopicSummary, merge_summaries


class _Parts:
    """Fake parts: lists of times; records when each part is opened and closed."""

    def __init__(self) -> None:
        self.events: list[str] = []

    def open(self, name_and_times):
        name, times = name_and_times
        self.events.append(f"open {name}")
        try:
            for t in times:
                self.events.append(f"read {name} {t}")
                yield (name, t)
        finally:
            self.events.append(f"close {name}")


def test_merge_in_time_orders_items_and_opens_each_part_only_when_reached():
    parts = _Parts()
    a, b, c = ("a", [0, 10, 20]), ("b", [30, 40]), ("c", [25, 50])
    merged = list(merge_in_time([(b, 30), (c, 25), (a, 0)], parts.open, lambda item: item[1]))
    assert merged == [("a", 0), ("a", 10), ("a", 20), ("c", 25), ("b", 30), ("b", 40), ("c", 50)]
    # b and c are opened only after a's items before their start were handed out
    assert parts.events.index("open c") > parts.events.index("read a 20")
    assert parts.events.index("open b") > parts.events.index("open c")


def test_merge_in_time_ties_go_to_the_earlier_part_and_unknown_starts_open_first():
    parts = _Parts()
    merged = list(
        merge_in_time(
            [(("late", [5, 7]), 5), (("early", [1, 5]), 1), (("?", [3]), None)], parts.open, lambda i: i[1]
        )
    )
    assert merged == [("early", 1), ("?", 3), ("early", 5), ("late", 5), ("late", 7)]
    assert parts.events[0] == "open ?"


def test_merge_in_time_closes_open_parts_when_the_consumer_stops():
    parts = _Parts()
    merged = merge_in_time([(("a", [0, 2, 4]), 0), (("b", [1, 3]), 1)], parts.open, lambda i: i[1])
    assert next(merged) == ("a", 0)
    assert next(merged) == ("b", 1)
    merged.close()
    assert "close a" in parts.events and "close b" in parts.events


def test_parts_are_put_in_time_order_whatever_order_they_are_named_in(split_noetic_bags, split_mcaps):
    for parts in (split_noetic_bags, split_mcaps):
        log = as_log_input([parts[2], parts[0], parts[1]])
        assert log.parts == tuple(parts) and log.is_split
        assert str(log) == " + ".join(str(p) for p in parts)


def test_parts_that_are_not_one_log_are_refused_naming_the_file(split_noetic_bags, split_mcaps, tmp_path):
    with pytest.raises(InputLogError, match=r"run_0\.mcap: mcap, but .*run_0\.bag is rosbag1"):
        as_log_input([split_noetic_bags[0], split_mcaps[0]])
    with pytest.raises(UsageError, match=r"run_1\.bag: named twice"):
        as_log_input([split_noetic_bags[1], split_noetic_bags[0], split_noetic_bags[1]])
    with pytest.raises(InputNotFoundError, match=r"run_9\.bag: no such file"):
        as_log_input([split_noetic_bags[0], tmp_path / "run_9.bag"])


def test_a_split_recording_summarises_as_the_whole_one(sample_bag, split_noetic_bags, split_mcaps):
    whole = {t.topic: t for t in inspect_log(sample_bag).topics}
    for parts in (split_noetic_bags, split_mcaps):
        summary = inspect_log(list(reversed(parts)))
        assert summary.parts == tuple(str(p) for p in parts)
        assert summary.message_count == sum(t.count for t in whole.values())
        for t in summary.topics:
            assert (t.count, t.first_ns, t.last_ns) == (
                whole[t.topic].count,
                whole[t.topic].first_ns,
                whole[t.topic].last_ns,
            ), t.topic
        assert summary.to_json_dict()["parts"] == [str(p) for p in parts]


def test_a_topic_with_two_types_means_the_files_are_not_parts_of_one_log():
    def part(path, type_name):
        topic = TopicSummary("/camera/image", type_name, 2, 0, 10)
        return LogSummary(path, "mcap", "ros2", None, True, 2, 0, 10, (topic,))

    with pytest.raises(SchemaError, match=r"b\.mcap: topic '/camera/image' is sensor_msgs/msg/Compressed"):
        merge_summaries(
            "a + b",
            [part("a.mcap", "sensor_msgs/msg/Image"), part("b.mcap", "sensor_msgs/msg/CompressedImage")],
        )


def test_raw_messages_of_split_parts_are_the_whole_recording_in_time_order(sample_bag, split_mcaps):
    def key(m):
        return m.channel.topic, m.log_time_ns, m.data

    whole = [key(m) for m in iter_raw_messages(sample_bag)]
    merged = list(iter_raw_messages(list(reversed(split_mcaps))))
    assert sorted(key(m) for m in merged) == sorted(whole)
    times = [m.log_time_ns for m in merged]
    assert times == sorted(times)


def test_raw_messages_of_split_ros1_bags_are_numbered_as_one_recording(sample_noetic_bag, split_noetic_bags):
    whole = list(iter_raw_messages(sample_noetic_bag))
    merged = list(iter_raw_messages(split_noetic_bags))
    assert [m.sequence for m in merged] == list(range(len(whole)))
    assert sorted((m.channel.topic, m.log_time_ns, m.data) for m in merged) == sorted(
        (m.channel.topic, m.log_time_ns, m.data) for m in whole
    )


def test_extras_of_split_mcaps_keep_each_distinct_record_once(split_mcaps):
    metadata, attachments = mcap_extras(split_mcaps)
    names = sorted((m.name, tuple(sorted(m.metadata.items()))) for m in metadata)
    assert names == [
        ("recorder", (("name", "tests split recorder"), ("robot", "sample"))),
        ("split", (("part", "0"),)),
        ("split", (("part", "1"),)),
        ("split", (("part", "2"),)),
    ]
    assert attachments == []

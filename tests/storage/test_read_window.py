"""read_window: which topics of a --start/--end selection are read over which times, and which
chunks that reads; on hand-built summaries (what mcap's Summary holds, and nothing else)."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from otas_logs.sources.read_window import ReadWindow, TopicWindows, planned_chunks, topic_windows

S = 1_000_000_000
T0 = 1_700_000_000 * S  # absolute log times, as recorders write them


def _summary(counts: dict[int, tuple[str, int]], duration_s: float = 10.0, chunks=()) -> SimpleNamespace:
    """``counts``: channel id -> (topic, message count), over ``duration_s`` from T0."""
    return SimpleNamespace(
        statistics=SimpleNamespace(
            message_count=sum(n for _, n in counts.values()),
            message_start_time=T0,
            message_end_time=T0 + round(duration_s * S),
            channel_message_counts={cid: n for cid, (_, n) in counts.items()},
        ),
        channels={cid: SimpleNamespace(id=cid, topic=topic) for cid, (topic, _) in counts.items()},
        chunk_indexes=list(chunks),
    )


CAMERA_LOG = _summary(
    {
        1: ("/camera/image", 100),  # 10 Hz over 10 s: dense
        2: ("/camera/info", 100),
        3: ("/tf", 500),  # 50 Hz
        4: ("/tf_static", 1),  # once, at the start: sparse
        5: ("/few", 16),  # 16 messages is few, however close together
        6: ("/slow", 40),  # 40 over 100 s would be slow, but over 10 s is 4 Hz: dense
        7: ("/unasked", 1000),
    }
)
ASKED = frozenset({"/camera/image", "/camera/info", "/tf", "/tf_static", "/few", "/slow"})


def test_dense_and_sparse_topics():
    split = topic_windows(CAMERA_LOG, ASKED, ReadWindow(T0 + 4 * S, T0 + 5 * S))
    assert split.dense == {"/camera/image", "/camera/info", "/tf", "/slow"}
    assert split.sparse == {"/tf_static", "/few"}
    assert split.dense | split.sparse == ASKED  # every topic asked, and only those
    assert "/unasked" not in split.dense | split.sparse


def test_a_topic_slower_than_one_message_every_two_seconds_is_sparse():
    log = _summary({1: ("/camera", 1000), 2: ("/gps", 40), 3: ("/gps_fast", 60)}, duration_s=100.0)
    split = topic_windows(log, frozenset({"/camera", "/gps", "/gps_fast"}), ReadWindow(T0 + 50 * S, None))
    assert split.sparse == {"/gps"}  # 2.5 s apart
    assert split.dense == {"/camera", "/gps_fast"}  # 1.67 s apart


def test_the_lead_and_tail_are_at_least_a_second_and_a_tenth():
    # the slowest dense topic is 4 Hz: three periods are 0.75 s, less than the minimum lead
    split = topic_windows(CAMERA_LOG, ASKED, ReadWindow(T0 + 4 * S, T0 + 5 * S))
    assert split.start_ns == T0 + 4 * S - 1 * S
    assert split.end_ns == T0 + 5 * S + 3 * S // 4  # three periods, more than the least tail

    fast = _summary({1: ("/camera", 300), 2: ("/tf", 1000)})  # 30 Hz at the slowest
    split = topic_windows(fast, frozenset({"/camera", "/tf"}), ReadWindow(T0 + 4 * S, T0 + 5 * S))
    assert split.start_ns == T0 + 3 * S
    assert split.end_ns == T0 + 5 * S + S // 10


def test_the_lead_is_three_periods_of_the_slowest_dense_topic():
    # 1 Hz GPS over 60 s: three periods, 3 s, lead and tail
    log = _summary({1: ("/camera", 600), 2: ("/gps", 60), 3: ("/map", 2)}, duration_s=60.0)
    topics = frozenset({"/camera", "/gps", "/map"})
    split = topic_windows(log, topics, ReadWindow(T0 + 30 * S, T0 + 31 * S))
    assert split.dense == {"/camera", "/gps"}
    assert split.sparse == {"/map"}  # a sparse topic's period does not widen the lead
    assert split.start_ns == pytest.approx(T0 + 27 * S, abs=1000)
    assert split.end_ns == pytest.approx(T0 + 34 * S, abs=1000)
    # without the GPS topic, the camera's 0.1 s period: the least lead and tail
    split = topic_windows(log, frozenset({"/camera", "/map"}), ReadWindow(T0 + 30 * S, T0 + 31 * S))
    assert (split.start_ns, split.end_ns) == (T0 + 29 * S, T0 + 31 * S + S * 3 // 10)


def test_counts_of_one_topic_on_several_channels_add_up():
    # 10 messages on each of two channels of /camera: 20 in all, more than few
    log = _summary({1: ("/camera", 10), 2: ("/camera", 10), 3: ("/other", 10)})
    split = topic_windows(log, frozenset({"/camera", "/other"}), ReadWindow(T0 + S, T0 + 2 * S))
    assert split.dense == {"/camera"}
    assert split.sparse == {"/other"}


def test_open_ends():
    split = topic_windows(CAMERA_LOG, ASKED, ReadWindow(None, T0 + 5 * S))
    assert split.start_ns is None
    assert split.end_ns == T0 + 5 * S + 3 * S // 4
    split = topic_windows(CAMERA_LOG, ASKED, ReadWindow(T0 + 4 * S, None))
    assert split.start_ns == T0 + 3 * S
    assert split.end_ns is None


@pytest.mark.parametrize(
    ("summary", "window"),
    [
        (CAMERA_LOG, ReadWindow()),  # no selection
        (SimpleNamespace(statistics=None, channels={}, chunk_indexes=[]), ReadWindow(T0 + S, T0 + 2 * S)),
        (_summary({1: ("/camera/image", 0)}), ReadWindow(T0 + S, T0 + 2 * S)),  # no messages
    ],
)
def test_without_a_selection_or_statistics_every_topic_is_read_whole(summary, window):
    assert topic_windows(summary, ASKED, window) == TopicWindows(ASKED, frozenset(), None, None)


def test_read_window_is_open_only_without_both_ends():
    assert ReadWindow().is_open
    assert not ReadWindow(start_ns=0).is_open
    assert not ReadWindow(end_ns=T0).is_open


def _chunk(offset: int, start_s: float, end_s: float, channels: tuple[int, ...]) -> SimpleNamespace:
    return SimpleNamespace(
        chunk_start_offset=offset,
        chunk_length=1000,
        message_start_time=T0 + round(start_s * S),
        message_end_time=T0 + round(end_s * S),
        message_index_offsets={cid: offset + 1000 for cid in channels},
    )


def chunks_in_order(log, topics, start_ns, end_ns):
    """The chunks of one set of topics over a window: a split without sparse topics."""
    return planned_chunks(log, TopicWindows(topics, frozenset(), start_ns, end_ns))


def test_chunks_in_order_near_the_times_and_of_the_topics():
    chunks = [
        _chunk(5000, 4.0, 5.0, (1, 2)),
        _chunk(0, 0.0, 1.0, (1, 2, 4)),  # /tf_static with the first images
        _chunk(1000, 1.0, 2.0, (1,)),
        _chunk(3000, 2.0, 3.0, (2,)),
        _chunk(4000, 3.0, 4.0, (1, 2)),
        _chunk(2000, 1.5, 2.5, (9,)),  # only a topic not read
    ]
    log = _summary({1: ("/camera/image", 100), 2: ("/tf", 500), 4: ("/tf_static", 1)}, chunks=chunks)
    dense = frozenset({"/camera/image", "/tf"})
    spans = chunks_in_order(log, dense, T0 + round(1.9 * S), T0 + 3 * S)
    # from the chunk holding 1.9 s up to the last starting before 3 s; by their first message time
    assert spans == [(1000, 2000), (3000, 4000)]
    assert chunks_in_order(log, frozenset({"/tf_static"}), None, None) == [(0, 1000)]
    assert chunks_in_order(log, dense, None, None) == [
        (0, 1000),
        (1000, 2000),
        (3000, 4000),
        (4000, 5000),
        (5000, 6000),
    ]
    # a chunk without message indexes may hold any topic: read
    log.chunk_indexes.append(
        SimpleNamespace(**{**vars(_chunk(6000, 2.2, 2.4, ())), "message_index_offsets": {}})
    )
    assert (6000, 7000) in chunks_in_order(log, dense, T0 + 2 * S, T0 + 3 * S)


def test_the_planned_chunks_are_the_windows_and_the_sparse_topics_each_once_in_time_order():
    chunks = [
        _chunk(2000, 2.0, 3.0, (1,)),
        _chunk(0, 0.0, 1.0, (1, 4)),  # /tf_static with the first images
        _chunk(1000, 1.0, 2.0, (1, 4)),  # and again, in the window
        _chunk(3000, 3.0, 4.0, (1,)),
    ]
    log = _summary({1: ("/camera/image", 100), 4: ("/tf_static", 2)}, chunks=chunks)
    images, static = frozenset({"/camera/image"}), frozenset({"/tf_static"})
    split = TopicWindows(images, static, T0 + round(1.5 * S), T0 + round(2.5 * S))
    # the first chunk for /tf_static alone, the second for both (fetched once), the third in the window
    assert planned_chunks(log, split) == [(0, 1000), (1000, 2000), (2000, 3000)]

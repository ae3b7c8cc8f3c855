"""Read only the part of an indexed MCAP that a ``--start/--end`` selection needs.

A frame in the selection needs messages from a little before it (the camera info, depth and
poses it is matched with) and after it (a depth image that comes later, a pose to interpolate
to). So the dense topics are read from a lead before the selection to a tail after it, and a
topic with few messages (``/tf_static``, a camera info sent once) is read whole: its one message
may be at the log's start. The lead is three of the slowest dense topic's periods and at least
a second; the tail is as many periods and at least 0.1 s. A topic slower than one message per
two seconds counts as sparse.

With every topic in every chunk, this is what lets a remote log's 10% slice fetch about 10%.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

__all__ = ["ReadWindow", "TopicWindows", "planned_chunks", "topic_windows"]

_SECOND = 1_000_000_000
_SPARSE_COUNT = 16
_SPARSE_PERIOD_NS = 2 * _SECOND
_MIN_LEAD_NS = _SECOND
_MIN_TAIL_NS = _SECOND // 10


@dataclass(frozen=True)
class ReadWindow:
    """The log times a reader is asked for: ``[start_ns, end_ns)``, None for open ends."""

    start_ns: int | None = None
    end_ns: int | None = None

    @property
    def is_open(self) -> bool:
        return self.start_ns is None and self.end_ns is None


@dataclass(frozen=True)
class TopicWindows:
    """Which topics are read over which log times."""

    dense: frozenset[str]
    sparse: frozenset[str]  # read whole
    start_ns: int | None  # of the dense topics, lead included
    end_ns: int | None


def topic_windows(summary: Any, topics: frozenset[str], window: ReadWindow) -> TopicWindows:
    """Split ``topics`` of an MCAP (its mcap ``Summary``) into dense and sparse (see the module)."""
    stats = summary.statistics
    if window.is_open or stats is None or stats.message_count == 0:
        return TopicWindows(topics, frozenset(), None, None)
    duration = max(stats.message_end_time - stats.message_start_time, 1)
    counts: dict[str, int] = {}
    for cid, channel in summary.channels.items():
        if channel.topic in topics:
            counts[channel.topic] = counts.get(channel.topic, 0) + stats.channel_message_counts.get(cid, 0)
    periods = {t: duration / n for t, n in counts.items() if n > _SPARSE_COUNT}
    dense = frozenset(t for t, p in periods.items() if p <= _SPARSE_PERIOD_NS)
    slowest = max([0, *(round(periods[t]) for t in dense)])
    start = None if window.start_ns is None else window.start_ns - max(_MIN_LEAD_NS, 3 * slowest)
    # after the selection only what its last frames pair with: a later depth image or pose
    end = None if window.end_ns is None else window.end_ns + max(_MIN_TAIL_NS, 3 * slowest)
    return TopicWindows(dense, topics - dense, start, end)


def planned_chunks(summary: Any, split: TopicWindows) -> Sequence[tuple[int, int]]:
    """The chunks a read split as ``split`` reads (the dense topics' window and the sparse
    topics' whole log), each once, in the order mcap reads them."""
    chosen = _chosen(summary, split.dense, split.start_ns, split.end_ns) if split.dense else []
    if split.sparse:
        chosen += _chosen(summary, split.sparse, None, None)
    unique = {c.chunk_start_offset: c for c in chosen}
    return [_span(c) for c in _in_order(unique.values())]


def _chosen(summary: Any, topics: frozenset[str], start_ns: int | None, end_ns: int | None) -> list[Any]:
    ids = {cid for cid, c in summary.channels.items() if c.topic in topics}
    return [
        c
        for c in summary.chunk_indexes
        if (start_ns is None or c.message_end_time >= start_ns)
        and (end_ns is None or c.message_start_time < end_ns)
        and (not c.message_index_offsets or not ids.isdisjoint(c.message_index_offsets))
    ]


def _in_order(chunks: Iterable[Any]) -> list[Any]:
    return sorted(chunks, key=lambda c: (c.message_start_time, c.chunk_start_offset))


def _span(chunk: Any) -> tuple[int, int]:
    return chunk.chunk_start_offset, chunk.chunk_start_offset + chunk.chunk_length

"""A remote object read by range requests, as a seekable binary file.

mcap reads a file in many small ``read`` calls (record by record); sent one request each, a
summary alone costs thousands. So the object is fetched in spans: the first and last
``edge_bytes`` at open (the header, and the footer with the summary), and then whole spans the
reader says it will read (an MCAP's chunks, in the order it reads them, :meth:`plan`). A read
that misses every span fetches ``block_bytes`` from where it starts.

Background threads fetch the next planned spans ahead of the reader: one ahead at first,
twice as many each time the reader goes on, ``ahead_bytes`` at most; so decoding and the models
do not wait on the network. Spans already read are dropped, so memory stays near ``ahead_bytes``
plus one span. What was fetched is also kept for the next open
of the same object (``storage.spans``).
"""

from __future__ import annotations

import bisect
import io
import threading
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from otas_logs.errors import InputLogError
from otas_logs.storage.filesystems import filesystem, storage_errors
from otas_logs.storage.spans import SHARED, TOTALS, FetchStats, forget_fetched
from otas_logs.storage.urls import ObjectUrl

if TYPE_CHECKING:
    from concurrent.futures import Future, ThreadPoolExecutor

__all__ = ["TOTALS", "FetchStats", "RangedObject", "forget_fetched", "is_ranged", "plan_reads"]

_MIB = 1 << 20
_MAX_BLOCK = 16 * _MIB
_MERGE_GAP = 64 * 1024  # what lies between two chunks: their message indexes
_MERGE_MAX = 16 * _MIB


class RangedObject(io.IOBase):
    """Read ``url`` (of ``size`` bytes) by range; a binary file opened for reading.

    Args:
        url: The object.
        size: Its size in bytes (from a listing or ``info``).
        edge_bytes: Fetched from each end at open.
        block_bytes: Fetched from a position outside every span.
        ahead_bytes: At most this much is fetched ahead of the reader.
    """

    def __init__(
        self,
        url: ObjectUrl,
        size: int,
        *,
        edge_bytes: int = 256 * 1024,
        block_bytes: int = 256 * 1024,
        ahead_bytes: int = 64 * _MIB,
    ) -> None:
        super().__init__()
        self.url, self.size, self.stats = url, size, FetchStats()
        self._fs = filesystem(url)
        self._block, self._ahead = block_bytes, ahead_bytes
        self._pos = 0
        self._spans: dict[int, bytes] = {}  # start -> data, fetched
        self._starts: list[int] = []  # sorted keys of _spans
        self._pinned: set[int] = set()  # the edges: read again and again (summary, header)
        self._plan: list[tuple[int, int]] = []  # (start, end) in reading order
        self._plan_index: dict[int, int] = {}  # start -> position in _plan
        self._plan_starts: list[int] = []  # sorted
        self._pending: dict[int, Future[bytes]] = {}
        self._blocks: list[tuple[int, int]] = []  # unplanned spans, oldest first
        self._depth, self._last_index = 1, -2  # planned spans fetched ahead; the last one read
        self._grow = block_bytes
        self._lock = threading.RLock()  # the spans: a background fetch may keep the whole object
        self._pool: ThreadPoolExecutor | None = None
        self._fetch_edges(edge_bytes)

    # -- io.IOBase --------------------------------------------------------------------------
    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def tell(self) -> int:
        return self._pos

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        base = {io.SEEK_SET: 0, io.SEEK_CUR: self._pos, io.SEEK_END: self.size}[whence]
        if base + offset < 0:
            raise ValueError(f"{self.url}: seek to {base + offset}, before the start")
        self._pos = base + offset
        return self._pos

    def read(self, size: int | None = -1) -> bytes:
        end = self.size if size is None or size < 0 else min(self.size, self._pos + size)
        out = bytearray()
        while self._pos < end:
            start, data = self._span_at(self._pos)
            piece = data[self._pos - start : end - start]
            out += piece
            self._pos += len(piece)
        return bytes(out)

    def readinto(self, buffer: Any) -> int:
        data = self.read(len(buffer))
        buffer[: len(data)] = data
        return len(data)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        self._spans.clear()
        self._starts.clear()
        super().close()

    # -- planning ---------------------------------------------------------------------------
    def plan(self, spans: Sequence[tuple[int, int]]) -> None:
        """The byte ranges ``[start, end)`` the reader will read next, in its order; each is
        fetched whole when first read, and the next ones ahead of it in the background. Spans
        that follow each other with less than ``_MERGE_GAP`` between them (an MCAP's chunks, with
        their message indexes between) are fetched together, up to ``_MERGE_MAX`` at a time."""
        merged: list[tuple[int, int]] = []
        for start, end in ((max(0, s), min(self.size, e)) for s, e in spans):
            if end <= start:
                continue
            if merged and 0 <= start - merged[-1][1] <= _MERGE_GAP and end - merged[-1][0] <= _MERGE_MAX:
                merged[-1] = (merged[-1][0], end)
            else:
                merged.append((start, end))
        self._plan = merged
        self._plan_index = {s: i for i, (s, _) in enumerate(self._plan)}
        self._plan_starts = sorted(self._plan_index)

    # -- fetching ---------------------------------------------------------------------------
    def _fetch(self, start: int, end: int) -> bytes:
        kept = SHARED.get(self.url.url, self.size, start, end)
        if kept is not None:
            return kept
        data = self._fetch_new(start, end)
        SHARED.put(self.url.url, self.size, start, data)
        return data

    def _fetch_new(self, start: int, end: int) -> bytes:
        with storage_errors(self.url):
            data = self._fs.cat_file(self.url.fs_path, start=start, end=end)
        self._count(1, len(data))
        return self._checked(start, end, bytes(data))

    def _checked(self, start: int, end: int, data: bytes) -> bytes:
        """``data`` if it is the range asked for; a server that ignores ``Range`` answers with the
        whole object, which is then kept whole (and never asked for again)."""
        if len(data) == end - start:
            return data
        if len(data) == self.size:
            if 0 not in self._spans or len(self._spans[0]) < self.size:
                self._keep(0, data, pinned=True)
            return data[start:end]
        raise InputLogError(
            f"{self.url}: asked for bytes {start}..{end}, the server sent {len(data)} "
            f"(the object changed while it was read?)"
        )

    def _count(self, requests: int, fetched: int) -> None:
        self.stats.add(requests, fetched)
        TOTALS.add(requests, fetched)

    def _fetch_edges(self, edge_bytes: int) -> None:
        if self.size <= 2 * edge_bytes:
            data = self._fetch(0, self.size)
            if 0 not in self._spans:
                self._keep(0, data, pinned=True)
            return
        tail = self.size - edge_bytes
        kept = [SHARED.get(self.url.url, self.size, s, e) for s, e in ((0, edge_bytes), (tail, self.size))]
        if kept[0] is not None and kept[1] is not None:
            self._keep(0, kept[0], pinned=True)
            self._keep(tail, kept[1], pinned=True)
            return
        with storage_errors(self.url):
            head_data, tail_data = self._fs.cat_ranges(
                [self.url.fs_path] * 2, [0, tail], [edge_bytes, self.size], on_error="raise"
            )
        self._count(2, len(head_data) + len(tail_data))
        head = self._checked(0, edge_bytes, bytes(head_data))
        if len(self._spans.get(0, b"")) == self.size:
            return  # the server sent the whole object: nothing more to fetch
        self._keep(0, head, pinned=True)
        self._keep(tail, self._checked(tail, self.size, bytes(tail_data)), pinned=True)
        SHARED.put(self.url.url, self.size, 0, head)
        SHARED.put(self.url.url, self.size, tail, self._spans[tail])

    def _keep(self, start: int, data: bytes, *, pinned: bool = False) -> None:
        with self._lock:
            if start not in self._spans:
                bisect.insort(self._starts, start)
            self._spans[start] = data
            if pinned:
                self._pinned.add(start)

    def _drop(self, start: int) -> None:
        with self._lock:
            if start in self._pinned or start not in self._spans:
                return
            del self._spans[start]
            self._starts.remove(start)

    def _span_at(self, pos: int) -> tuple[int, bytes]:
        """The fetched span holding ``pos``, fetching (or waiting for) one when none does."""
        with self._lock:
            i = bisect.bisect_right(self._starts, pos) - 1
            if i >= 0:
                start = self._starts[i]
                data = self._spans[start]
                if pos < start + len(data):
                    return start, data
        planned = self._planned_at(pos)
        if planned is None:
            return pos, self._fetch_block(pos)
        index, (start, end) = planned
        future = self._pending.pop(start, None)
        data = future.result() if future is not None else self._fetch(start, end)
        self._forget_before(index)
        self._keep(start, data)
        self._read_ahead(index)
        return start, data

    def _fetch_block(self, pos: int) -> bytes:
        """An unplanned read: a block from ``pos``, doubling while the reads run on in sequence
        (a file streamed from the start), the older blocks dropped."""
        sequential = bool(self._blocks) and self._blocks[-1][1] == pos
        self._grow = min(self._grow * 2, _MAX_BLOCK) if sequential else self._block
        end = min(self.size, pos + self._grow)
        data = self._fetch(pos, end)
        self._keep(pos, data)
        self._blocks.append((pos, end))
        while len(self._blocks) > 2:
            self._drop(self._blocks.pop(0)[0])
        return data

    def _planned_at(self, pos: int) -> tuple[int, tuple[int, int]] | None:
        """The planned span holding ``pos`` (mcap reads a chunk from a few bytes into it)."""
        i = bisect.bisect_right(self._plan_starts, pos) - 1
        if i < 0:
            return None
        start = self._plan_starts[i]
        index = self._plan_index[start]
        end = self._plan[index][1]
        return (index, (start, end)) if pos < end else None

    def _forget_before(self, index: int) -> None:
        """Drop the planned spans before ``index``: the reader has moved past them."""
        for s, _ in self._plan[max(0, index - 2) : index]:
            self._drop(s)

    def _read_ahead(self, index: int) -> None:
        # slow start: one span ahead, doubling while the reader goes on reading them, so a short
        # read (the image probe's few chunks) leaves little fetched for nothing
        self._depth = min(self._depth * 2, len(self._plan)) if self._last_index == index - 1 else 1
        self._last_index = index
        budget = self._ahead
        for s, e in self._plan[index + 1 : index + 1 + self._depth]:
            budget -= e - s
            if budget < 0:
                break
            if s in self._pending or s in self._spans:
                continue
            if self._pool is None:
                from concurrent.futures import ThreadPoolExecutor  # noqa: PLC0415 - `--help` does not wait for it

                self._pool = ThreadPoolExecutor(max_workers=4, thread_name_prefix="otas-fetch")
            self._pending[s] = self._pool.submit(self._fetch, s, e)


def plan_reads(stream: object, spans: Sequence[tuple[int, int]]) -> None:
    """Tell a :class:`RangedObject` what will be read next (a local file needs no telling)."""
    if isinstance(stream, RangedObject):
        stream.plan(spans)


def is_ranged(stream: object) -> bool:
    """Whether ``stream`` is a remote object read by range (where every read is a request)."""
    return isinstance(stream, RangedObject)

"""What range reads fetch: the counts every read adds to, and the spans kept across opens.

The scan, the image probe and the read each open a log; what one of them fetched (the summary,
the selection's first chunks) serves the next from memory, up to 128 MiB, oldest dropped first.
"""

from __future__ import annotations

import bisect
import threading
from collections import OrderedDict
from dataclasses import dataclass, field

__all__ = ["SHARED", "TOTALS", "FetchStats", "forget_fetched"]

_MIB = 1 << 20


@dataclass
class FetchStats:
    """What one object's reading fetched: requests and bytes (for the benchmark and the note)."""

    requests: int = 0
    bytes_fetched: int = 0
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False, compare=False)

    def add(self, requests: int, fetched: int) -> None:
        """Count ``requests`` more requests that fetched ``fetched`` bytes (from any thread)."""
        with self._lock:
            self.requests += requests
            self.bytes_fetched += fetched


# every RangedObject's fetches in this process: what `bench storage` reports
TOTALS = FetchStats()


class _SharedSpans:
    """Spans fetched lately, across the opens of an object in this process: the scan, the image
    probe and the read each open the log, and read its summary and first chunks again."""

    def __init__(self, budget_bytes: int) -> None:
        self._budget, self._held = budget_bytes, 0
        self._lock = threading.Lock()
        self._order: OrderedDict[tuple[str, int, int], int] = OrderedDict()  # oldest first -> length
        self._starts: dict[tuple[str, int], list[int]] = {}
        self._data: dict[tuple[str, int, int], bytes] = {}

    def get(self, url: str, size: int, start: int, end: int) -> bytes | None:
        """The bytes ``[start, end)`` if one kept span holds them all."""
        with self._lock:
            starts = self._starts.get((url, size), [])
            i = bisect.bisect_right(starts, start) - 1
            if i < 0:
                return None
            key = (url, size, starts[i])
            data = self._data[key]
            if end > starts[i] + len(data):
                return None
            self._order.move_to_end(key)
            return data[start - starts[i] : end - starts[i]]

    def put(self, url: str, size: int, start: int, data: bytes) -> None:
        if len(data) > self._budget // 4:
            return  # a whole object (a server that ignores ranges) would push out everything else
        key = (url, size, start)
        with self._lock:
            if key in self._data:
                return
            self._data[key] = data
            self._order[key] = len(data)
            bisect.insort(self._starts.setdefault((url, size), []), start)
            self._held += len(data)
            while self._held > self._budget:
                old, length = self._order.popitem(last=False)
                del self._data[old]
                self._starts[old[:2]].remove(old[2])
                self._held -= length

    def clear(self) -> None:
        with self._lock:
            self._order.clear()
            self._starts.clear()
            self._data.clear()
            self._held = 0


SHARED = _SharedSpans(128 * _MIB)


def forget_fetched() -> None:
    """Drop the spans kept across opens: the next read of every object fetches afresh (a cold
    measurement; an object known to have changed in place)."""
    SHARED.clear()

"""``otas-logs bench storage``: what reading a log from object storage fetches, and how fast.

For one log in a bucket (and, to compare, the same file on local disk) it measures:
``info`` (the summary and message indexes only), frames of a time slice (``--start/--end`` over
``slice_fraction`` of the log, from its middle), and a full frame read, each as requests, bytes
fetched against the object's size, seconds and frames/s. Every fetch is counted by
:data:`~otas_logs.storage.ranged.TOTALS`, so nothing is estimated.
"""

from __future__ import annotations

import functools
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from otas_logs.errors import InputLogError
from otas_logs.frames.options import ReaderOptions
from otas_logs.frames.reader import FrameReader
from otas_logs.sources.inspect import inspect_log
from otas_logs.sources.summary import LogSummary
from otas_logs.storage.filesystems import filesystem, storage_errors
from otas_logs.storage.objects import size_of
from otas_logs.storage.spans import TOTALS, forget_fetched
from otas_logs.storage.urls import Location, ObjectUrl

__all__ = ["StorageBenchRow", "format_storage_bench", "run_storage_bench"]

_MIB = 1 << 20


@dataclass(frozen=True)
class StorageBenchRow:
    """One measurement.

    Attributes:
        what: ``download`` (the whole object, one plain download), ``info``, ``slice`` or ``full``.
        where: ``remote`` or ``local``.
        requests: Range requests sent (0 for local).
        fetched_bytes: Bytes fetched (0 for local).
        size_bytes: The log's size.
        seconds: Wall time.
        frames: Frames read (0 for ``info``).
    """

    what: str
    where: str
    requests: int
    fetched_bytes: int
    size_bytes: int
    seconds: float
    frames: int

    @property
    def fetched_percent(self) -> float:
        return 100.0 * self.fetched_bytes / max(self.size_bytes, 1)


def run_storage_bench(
    url: ObjectUrl, local: Path | None = None, *, slice_fraction: float = 0.1
) -> list[StorageBenchRow]:
    """Measure ``url`` (and ``local``, the same log on disk, when given); see the module.

    Args:
        url: The log in object storage.
        local: The same log on local disk, read the same ways for comparison; None: not read.
        slice_fraction: The share of the log's time the slice reads, from its middle.

    Returns:
        ``download``, then ``info``, ``slice`` and ``full`` of the remote log, then of the local one.

    Raises:
        InputLogError: The log has no messages, or cannot be read.
        InputNotFoundError: The object does not exist.
    """
    size = size_of(url)
    summary = inspect_log(url)
    if summary.start_ns is None or summary.end_ns is None:
        raise InputLogError(f"{url}: no messages to read")
    span_s = (summary.end_ns - summary.start_ns) / 1e9
    start_s = span_s * (0.5 - slice_fraction / 2)
    window = ReaderOptions(start_s=start_s, end_s=start_s + span_s * slice_fraction)
    rows = []
    logs: list[tuple[str, Location]] = [("remote", url)] + ([("local", local)] if local is not None else [])
    # what the server gives one plain download of the whole object: the ceiling of a full read
    rows.append(_measured("download", "remote", size, functools.partial(_download, url)))
    for where, log in logs:
        rows.append(_measured("info", where, size, functools.partial(_info, log)))
        rows.append(_measured("slice", where, size, functools.partial(_frames, log, window, summary)))
        rows.append(_measured("full", where, size, functools.partial(_frames, log, ReaderOptions(), summary)))
    return rows


def _download(url: ObjectUrl) -> int:
    with tempfile.TemporaryDirectory(prefix="otas-logs-bench-") as folder, storage_errors(url):
        filesystem(url).get_file(url.fs_path, str(Path(folder) / "object"))
    return 0


def _info(log: Location) -> int:
    inspect_log(log)
    return 0


def _frames(log: Location, options: ReaderOptions, summary: LogSummary) -> int:
    return sum(1 for _ in FrameReader(log, options, summary=summary))


def _measured(what: str, where: str, size: int, work: Callable[[], int]) -> StorageBenchRow:
    forget_fetched()  # each measurement cold: nothing kept from the one before
    requests, fetched = TOTALS.requests, TOTALS.bytes_fetched
    started = time.perf_counter()
    frames = work()
    seconds = time.perf_counter() - started
    return StorageBenchRow(
        what, where, TOTALS.requests - requests, TOTALS.bytes_fetched - fetched, size, seconds, frames
    )


def format_storage_bench(rows: list[StorageBenchRow]) -> str:
    """The rows as a table, with MiB/s over the log's size for the full reads.

    Args:
        rows: What :func:`run_storage_bench` measured.

    Returns:
        The table, one line per row under a header line.
    """
    heads = ("what", "where", "requests", "fetched MiB", "% of log", "s", "frames", "frames/s", "MiB/s")
    widths = (8, 7, 9, 12, 9, 8, 7, 9, 8)
    lines = [" ".join(f"{h:>{w}}" for h, w in zip(heads, widths, strict=True))]
    for r in rows:
        rate = r.frames / r.seconds if r.frames else 0.0
        mib_s = r.size_bytes / _MIB / r.seconds if r.what in ("full", "download") else 0.0
        lines.append(
            f"{r.what:>8} {r.where:>7} {r.requests:9d} {r.fetched_bytes / _MIB:12.2f} "
            f"{r.fetched_percent:8.2f}% {r.seconds:8.2f} {r.frames:7d} {rate:9.1f} {mib_s:8.0f}"
        )
    return "\n".join(lines)

"""One log: a file, a rosbag2 folder, or the parts of one recording split over several files.

ROS 1 ``rosbag record --split`` writes ``run_0.bag, run_1.bag, ...``; MCAP recorders and bare
``.db3`` files split the same way. Parts given together are read as one log: their messages are
merged in log-time order, whatever order the parts were named in. A rosbag2 folder whose
``metadata.yaml`` lists several storage files is one part (rosbags reads its files in sequence).

Parts are opened only when the merge reaches their first message, so a recording split into
a hundred files holds one or two of them open at a time.
"""

from __future__ import annotations

import heapq
import logging
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar, Union

from otas_logs.errors import InputLogError, UsageError
from otas_logs.sources.detect import LogFormat, detect_log_format
from otas_logs.sources.mcap_chunks import read_summary
from otas_logs.sources.rosbags_io import open_rosbags_reader
from otas_logs.storage.objects import is_folder, list_prefix
from otas_logs.storage.staging import stage
from otas_logs.storage.urls import Location, ObjectUrl, as_location

__all__ = [
    "LOG_SUFFIXES",
    "LogInput",
    "LogLike",
    "as_log_input",
    "merge_in_time",
    "merge_parts",
    "part_start_ns",
]

_log = logging.getLogger("otas_logs")  # the CLI shows these on stderr
LOG_SUFFIXES = (".mcap", ".bag", ".db3")  # the files a folder or prefix is searched for
T = TypeVar("T")
P = TypeVar("P")


@dataclass(frozen=True)
class LogInput:
    """The parts of one log (one part for an unsplit log), all of one container format; from
    :func:`as_log_input`, the parts are in time order (by their first message)."""

    parts: tuple[Location, ...]
    format: LogFormat
    # each part's first log time (None: unknown), read once from the indexes; () when not read yet
    starts_ns: tuple[int | None, ...] = ()

    @property
    def path(self) -> Location:
        """The first part as named: what single-file messages and output names refer to."""
        return self.parts[0]

    @property
    def is_split(self) -> bool:
        return len(self.parts) > 1

    def __str__(self) -> str:
        if len(self.parts) <= 3:
            return " + ".join(str(p) for p in self.parts)
        return f"{self.parts[0]} + {len(self.parts) - 1} more parts"


LogLike = Union[
    str, "os.PathLike[str]", ObjectUrl, Sequence[Union[str, "os.PathLike[str]", ObjectUrl]], LogInput
]


def as_log_input(log: LogLike) -> LogInput:
    """A :class:`LogInput` from a path, several paths (the parts of one recording, in any order) or
    a LogInput.

    Args:
        log: A path, several paths, or a LogInput (returned as it is).

    Returns:
        The log, its parts sorted by their first log time (parts whose start is unknown last).

    Raises:
        UsageError: When no path is given or one file is named twice.
        InputNotFoundError: When a path does not exist.
        InputLogError: When a path is not a readable log, or the parts differ in format.
    """
    if isinstance(log, LogInput):
        return log
    named = [log] if isinstance(log, (str, os.PathLike, ObjectUrl)) else list(log)
    paths = [
        p
        for item in named
        for p in _expanded(as_location(os.fspath(item) if isinstance(item, os.PathLike) else item))
    ]
    if not paths:
        raise UsageError("no log given")
    seen: dict[object, Location] = {}
    for path in paths:
        # realpath, unlike resolve(), raises no error on a symlink loop
        key = path.url if isinstance(path, ObjectUrl) else Path(os.path.realpath(path))
        if key in seen:
            raise UsageError(f"{path}: named twice among the parts of one log")
        seen[key] = path
    formats = [detect_log_format(p) for p in paths]
    paths = [_readable(p, fmt) for p, fmt in zip(paths, formats, strict=True)]
    for path, fmt in zip(paths, formats, strict=True):
        if fmt is not formats[0]:
            raise InputLogError(
                f"{path}: {fmt.value}, but {paths[0]} is {formats[0].value}: "
                "the parts of one log must share a format"
            )
    if len(paths) == 1:
        return LogInput((paths[0],), formats[0])
    starts = [part_start_ns(p, formats[0]) for p in paths]
    order = sorted(range(len(paths)), key=lambda i: (starts[i] is None, starts[i] or 0, i))
    return LogInput(tuple(paths[i] for i in order), formats[0], tuple(starts[i] for i in order))


def _expanded(location: Location) -> list[Location]:
    """A prefix in object storage that is not a rosbag2 bag: the log files under it, as the
    parts of one split recording."""
    if not isinstance(location, ObjectUrl) or not is_folder(location):
        return [location]
    found = [url for url, _ in list_prefix(location)]
    if any(url.name == "metadata.yaml" for url in found):
        return [location]  # a rosbag2 bag folder
    parts: list[Location] = [url for url in found if url.suffix in LOG_SUFFIXES]
    if not parts:
        raise InputLogError(f"{location}: no log files ({', '.join(LOG_SUFFIXES)}) under the prefix")
    return parts


def _readable(location: Location, fmt: LogFormat) -> Location:
    """``location`` as the readers open it: an MCAP in object storage is read by range; a ROS
    bag there is copied to a temporary local file first (rosbags opens files by path)."""
    if not isinstance(location, ObjectUrl) or fmt is LogFormat.MCAP:
        return location
    local = stage(location, folder=fmt is LogFormat.ROSBAG2_FOLDER)
    _log.info(f"{location}: a {fmt.value} log is not read by range: copied to a temporary local file")
    return local


def part_start_ns(path: Location, fmt: LogFormat) -> int | None:
    """The first log time of one part, from its index (no message is read); None when unknown."""
    if fmt is LogFormat.MCAP:
        try:
            summary = read_summary(path)
        except (OSError, ValueError, InputLogError):
            return None  # damaged: the reader says so when it opens the part
        return None if summary is None else summary.start_ns

    if isinstance(path, ObjectUrl):
        raise InputLogError(f"{path}: a {fmt.value} log in object storage is read from a local copy")
    reader = open_rosbags_reader(path, fmt)
    try:
        return reader.start_time if reader.message_count else None
    finally:
        reader.close()


def merge_parts(
    log: LogInput, open_part: Callable[[Location], Iterator[T]], time_ns: Callable[[T], int]
) -> Iterator[T]:
    """The items of every part of ``log`` in ``time_ns`` order; see :func:`merge_in_time`."""
    if not log.is_split:
        return open_part(log.path)
    starts = log.starts_ns or tuple(part_start_ns(p, log.format) for p in log.parts)
    return merge_in_time(list(zip(log.parts, starts, strict=True)), open_part, time_ns)


def merge_in_time(
    parts: Sequence[tuple[P, int | None]], open_part: Callable[[P], Iterator[T]], time_ns: Callable[[T], int]
) -> Iterator[T]:
    """The items of ``parts`` (each with its start time, None if unknown) in ``time_ns`` order;
    ties go to the earlier-starting part. Each part's items must be in time order.

    A part is opened once the merge reaches its start time (one whose start is unknown, at once),
    and the parts still open are closed when the consumer stops early.
    """
    waiting = sorted(parts, key=lambda part: (part[1] is not None, part[1] or 0))
    heap: list[tuple[int, int, T, Iterator[T]]] = []
    rank = 0
    try:
        while heap or waiting:
            # open every part that starts before the next item already in hand
            while waiting and (not heap or waiting[0][1] is None or waiting[0][1] <= heap[0][0]):
                items = open_part(waiting.pop(0)[0])
                first = next(items, None)
                if first is not None:
                    heapq.heappush(heap, (time_ns(first), rank, first, items))
                    rank += 1
            if not heap:
                continue
            _, part_rank, item, items = heap[0]
            yield item
            following = next(items, None)
            if following is None:
                heapq.heappop(heap)
            else:
                heapq.heapreplace(heap, (time_ns(following), part_rank, following, items))
    finally:
        for *_, items in heap:
            close = getattr(items, "close", None)
            if close is not None:
                close()

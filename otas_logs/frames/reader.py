"""``read_frames``: synchronised frames from a log, decoded ahead of the consumer in a thread.

The producer thread reads, decodes and assembles frames into a bounded queue, so decoding
overlaps with whatever the consumer does, and memory is bounded by the queue and the
assembler's wait window.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import TypeVar

from otas_logs.errors import InputLogError
from otas_logs.frames.assembler import FrameAssembler
from otas_logs.frames.options import ReaderOptions
from otas_logs.frames.records import Frame, FrameBatch, ReadReport
from otas_logs.frames.topics import resolve_topics
from otas_logs.sources.detect import LogFormat, detect_log_format
from otas_logs.sources.messages import MessageStream
from otas_logs.sources.summary import LogSummary, TopicSummary

__all__ = ["FrameReader", "read_frame_batches", "read_frames", "same_size_batches"]

T = TypeVar("T")

_DONE = object()


def _topic_list(path: Path, fmt: LogFormat) -> tuple[tuple[TopicSummary, ...], int | None]:
    """Topics with types and rates; cheap for indexed MCAP (the summary), a connection list otherwise."""
    if fmt is LogFormat.MCAP:
        from otas_logs.sources.mcap_scan import scan_mcap  # noqa: PLC0415

        summary = scan_mcap(path)
        return summary.topics, summary.start_ns
    from otas_logs.sources.rosbags_scan import open_rosbags_reader  # noqa: PLC0415

    reader = open_rosbags_reader(path, fmt)
    try:
        duration = max(reader.duration, 1)
        topics = tuple(
            TopicSummary(c.topic, c.msgtype, c.msgcount, reader.start_time, reader.start_time + duration)
            for c in reader.connections
        )
        return topics, reader.start_time
    finally:
        reader.close()


class FrameReader:
    """Iterate once over a log's frames; :attr:`report` says what was used and skipped."""

    def __init__(
        self, path: str | Path, options: ReaderOptions | None = None, *, summary: LogSummary | None = None
    ) -> None:
        """``summary``: the log's ``inspect_log`` result when the caller has one (saves a second scan)."""
        self.path = Path(path)
        self.options = options or ReaderOptions()
        self.format = detect_log_format(self.path)
        if summary is not None:
            topics, start_ns = summary.topics, summary.start_ns
        else:
            topics, start_ns = _topic_list(self.path, self.format)
        self.topics = resolve_topics(self.path, topics, self.options, start_ns)
        self.report = ReadReport(topics=self.topics.sources)

    def __iter__(self) -> Iterator[Frame]:
        frames: queue.Queue[object] = queue.Queue(maxsize=self.options.queue_size)
        stop = threading.Event()
        worker = threading.Thread(
            target=self._produce, args=(frames, stop), name="otas-frame-reader", daemon=True
        )
        worker.start()
        try:
            while True:
                item = frames.get()
                if item is _DONE:
                    return
                if isinstance(item, BaseException):
                    raise item
                yield item  # type: ignore[misc]
        finally:
            stop.set()
            worker.join(timeout=5.0)

    def _produce(self, frames: queue.Queue[object], stop: threading.Event) -> None:
        def put(item: object) -> bool:
            while not stop.is_set():
                try:
                    frames.put(item, timeout=0.1)
                    return True
                except queue.Full:
                    continue
            return False

        try:
            assembler = FrameAssembler(self.topics, self.options, self.report)
            stream = MessageStream(self.path, self.format, self.topics.all)
            for message in stream:
                for frame in assembler.push(message):
                    if not put(frame):
                        return
                if assembler.done or stop.is_set():
                    break
            for frame in assembler.finish():
                if not put(frame):
                    return
            self.report.warnings.extend(stream.warnings)
            if self.report.frames == 0:
                put(InputLogError(self._nothing_read(assembler)))
                return
            put(_DONE)
        except BaseException as err:  # handed to the consumer, which re-raises it
            put(err)

    def _nothing_read(self, assembler: FrameAssembler) -> str:
        if not assembler.first_errors:
            return f"{self.path}: no frames on {self.topics.rgb!r} in the selected range"
        reasons = "; ".join(
            f"{self.report.skipped[r]} frames: {detail}" for r, detail in assembler.first_errors.items()
        )
        return f"{self.path}: no frame could be assembled ({reasons})"


def read_frames(path: str | Path, options: ReaderOptions | None = None) -> Iterator[Frame]:
    yield from FrameReader(path, options)


def read_frame_batches(
    path: str | Path, batch_size: int, options: ReaderOptions | None = None
) -> Iterator[FrameBatch]:
    batch: list[Frame] = []
    for frame in FrameReader(path, options):
        batch.append(frame)
        if len(batch) == batch_size:
            yield FrameBatch(tuple(batch))
            batch = []
    if batch:
        yield FrameBatch(tuple(batch))


def same_size_batches(items: Iterable[T], size: int) -> Iterator[list[T]]:
    """Consecutive items (frames, or anything with ``.rgb``) in groups of at most ``size``; a change
    of image size starts a new group, since encoders take one size per batch."""
    batch: list[T] = []
    for item in items:
        if batch and item.rgb.shape != batch[0].rgb.shape:  # type: ignore[attr-defined]
            yield batch
            batch = []
        batch.append(item)
        if len(batch) == size:
            yield batch
            batch = []
    if batch:
        yield batch

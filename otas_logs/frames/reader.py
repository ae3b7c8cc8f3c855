"""``read_frames``: synchronised frames from a log, decoded ahead of the consumer in a thread.

The producer thread reads, decodes and assembles frames into a bounded queue, so decoding
overlaps with whatever the consumer does, and memory is bounded by the queue and the
assembler's wait window.
"""

from __future__ import annotations

import heapq
import itertools
import queue
import threading
from collections.abc import Iterable, Iterator, Sequence
from typing import Protocol, TypeVar

import numpy as np

from otas_logs.errors import InputLogError
from otas_logs.frames.assembler import FrameAssembler
from otas_logs.frames.clocks import when
from otas_logs.frames.options import ReaderOptions
from otas_logs.frames.records import Frame, ReadReport
from otas_logs.frames.tf_buffer import TfCycleError
from otas_logs.frames.topics import resolve_cameras
from otas_logs.ros.typestore import VIDEO_TYPE, normalize_type_name
from otas_logs.sources.detect import LogFormat
from otas_logs.sources.image_probe import probe_images
from otas_logs.sources.log_input import LogInput, LogLike, as_log_input
from otas_logs.sources.mcap_scan import scan_mcap
from otas_logs.sources.messages import MessageStream
from otas_logs.sources.read_window import ReadWindow
from otas_logs.sources.rosbags_io import open_rosbags_reader
from otas_logs.sources.summary import LogSummary, TopicSummary, merge_summaries
from otas_logs.storage.urls import Location, local_path

__all__ = [
    "FrameReader",
    "camera_batches",
    "mixed_size_batches",
    "read_frames",
    "same_size_batches",
    "size_groups",
    "windows",
]


class _HasRgb(Protocol):
    @property
    def rgb(self) -> np.ndarray: ...


T = TypeVar("T", bound=_HasRgb)

_DONE = object()


def _topic_list(log: LogInput) -> tuple[tuple[TopicSummary, ...], int | None]:
    """Topics with types and rates; cheap for indexed MCAP (the summary), a connection list otherwise."""
    parts = [_part_topic_list(path, log.format) for path in log.parts]
    if not log.is_split:
        return parts[0].topics, parts[0].start_ns
    merged = merge_summaries(str(log), parts)
    return merged.topics, merged.start_ns


def _part_topic_list(path: Location, fmt: LogFormat) -> LogSummary:
    if fmt is LogFormat.MCAP:
        return scan_mcap(path)

    reader = open_rosbags_reader(local_path(path), fmt)
    try:
        start, duration = reader.start_time, max(reader.duration, 1)
        topics = tuple(
            TopicSummary(c.topic, c.msgtype, c.msgcount, start, start + duration) for c in reader.connections
        )
    finally:
        reader.close()
    return LogSummary(
        str(path), fmt.value, None, None, True, sum(t.count for t in topics), start, None, topics
    )


class FrameReader:
    """Iterate once over a log's frames; :attr:`report` says what was used and skipped."""

    def __init__(
        self, log: LogLike, options: ReaderOptions | None = None, *, summary: LogSummary | None = None
    ) -> None:
        """``log``: a path, or the parts of one split recording (read as one log, in time order).
        ``summary``: the log's ``inspect_log`` result when the caller has one (saves a second scan)."""
        self.log = as_log_input(log)
        self.path = self.log.path
        self.format = self.log.format
        self.options = options or ReaderOptions()
        if summary is not None:
            topics, start_ns = summary.topics, summary.start_ns
        else:
            topics, start_ns = _topic_list(self.log)
        self._summary = topics
        # a video topic is read from the start (see _produce), and so probed there
        video = any(normalize_type_name(t.type) == VIDEO_TYPE for t in topics)
        self._selection = ReadWindow(*self.options.selection_ns(start_ns or 0))
        probes = probe_images(self.log, topics, None if video else self._selection)
        # one camera, or with --camera all every camera: read together, in one pass over the log
        self.cameras = resolve_cameras(str(self.log), topics, self.options, start_ns, probes)
        self.topics = self.cameras[0]
        warnings = [w for c in self.cameras for w in c.warnings]
        self.report = ReadReport(topics=self.topics.sources, warnings=warnings)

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
                assert isinstance(item, Frame)  # the producer puts frames, errors and _DONE only
                yield item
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
            source = str(self.log)
            several = len(self.cameras) > 1
            assemblers = [
                FrameAssembler(c, self.options, self.report, source=source, label=c.camera if several else "")
                for c in self.cameras
            ]
            # a video colour topic is read from the start: a frame may need the packets since an
            # earlier keyframe
            window = None if any(a.video for a in assemblers) else self._selection
            stream = MessageStream(self.log, {t for a in assemblers for t in a.topics.all}, window)
            retired: set[FrameAssembler] = set()  # cameras stopped by an error of their own
            for frame in self._assembled(stream, assemblers, retired, stop):
                if not put(frame):
                    return
            self.report.warnings.extend(stream.warnings)
            for assembler in assemblers:
                self.report.warnings.extend(assembler.note_warnings())
            if self.report.frames == 0:
                put(InputLogError(self._nothing_read(assemblers[0])))
                return
            for a in assemblers:  # several cameras: one that gave nothing is said, not fatal
                if not a.emitted and a not in retired:  # a retired one was said when it stopped
                    why = "; ".join(a.first_errors.values()) or "no colour image in the selected range"
                    self.report.warnings.append(
                        f"camera {a.topics.camera} ({a.topics.rgb}) gave no frame: {why}"
                    )
            put(_DONE)
        except BaseException as err:  # handed to the consumer, which re-raises it
            put(err)

    def _assembled(
        self,
        stream: MessageStream,
        assemblers: list[FrameAssembler],
        retired: set[FrameAssembler],
        stop: threading.Event,
    ) -> Iterator[Frame]:
        """Each message to every camera that reads its topic (TF to all), frames as they come.
        With several cameras, one that fails (an unregistered depth with no camera info, say) is
        retired with a warning and the others go on; a TF cycle stops every camera alike.

        Several cameras' frames come out in colour log-time order: a camera's frame is held
        until no camera can still give an earlier one (its colour images waiting for depth, say),
        so what is written from them stays in log-time order."""
        routes: dict[str, list[FrameAssembler]] = {}
        for assembler in assemblers:
            for topic in assembler.topics.all:
                routes.setdefault(topic, []).append(assembler)
        several = len(assemblers) > 1
        held = _LogTimeOrder()
        for message in stream:
            for assembler in routes[message.topic]:
                if assembler in retired:
                    continue
                frames = self._guarded(assembler.push(message), assembler, retired)
                if not several:  # one camera: its frames are in order already
                    yield from frames
                    continue
                held.extend(frames)
            if several:
                waiting = [a.waiting_since_ns for a in assemblers if a not in retired and not a.done]
                yield from held.release(min([message.log_time_ns, *(w for w in waiting if w is not None)]))
            if all(a.done or a in retired for a in assemblers) or stop.is_set():
                break
        for assembler in assemblers:
            if assembler in retired:
                continue
            frames = self._guarded(assembler.finish(), assembler, retired)
            if several:
                held.extend(frames)
            else:
                yield from frames
        yield from held.release(None)

    def _guarded(
        self, frames: Iterator[Frame], assembler: FrameAssembler, retired: set[FrameAssembler]
    ) -> Iterator[Frame]:
        try:
            yield from frames
        except TfCycleError:
            raise
        except InputLogError as err:
            if len(self.cameras) == 1:
                raise
            retired.add(assembler)
            t = assembler.topics
            self.report.warnings.append(f"camera {t.camera} ({t.rgb}) stopped: {err}")

    def _nothing_read(self, assembler: FrameAssembler) -> str:
        # the CLI prints the warnings only after a read that succeeds: a truncation must be said here
        warned = "".join(f"; {w}" for w in self.report.warnings)
        if not assembler.selected and (self.options.start_s is not None or self.options.end_s is not None):
            return f"{self.log}: {self._empty_range(assembler)}{warned}"
        if not assembler.first_errors:
            return f"{self.log}: no frames on {assembler.topics.rgb!r} in the selected range{warned}"
        reasons = "; ".join(
            [f"{self.report.skipped[r]} frames: {detail}" for r, detail in assembler.first_errors.items()]
            + assembler.note_warnings()  # e.g. every transform NaN: why the TF had no path
        )
        return f"{self.log}: no frame could be assembled ({reasons}){warned}"

    def _empty_range(self, assembler: FrameAssembler) -> str:
        """Which log-time range was asked for, and when the colour images were logged."""
        start, end = assembler.selection_ns
        asked = " and ".join(
            f"{flag} {seconds:g} ({when(ns)})"
            for flag, seconds, ns in (
                ("`start_s`", self.options.start_s, start),
                ("`end_s`", self.options.end_s, end),
            )
            if seconds is not None and ns is not None
        )
        firsts = [t.first_ns for t in self._summary if t.first_ns is not None]
        lasts = [t.last_ns for t in self._summary if t.last_ns is not None]
        runs = f"; the log runs from {when(min(firsts))} to {when(max(lasts))}" if firsts and lasts else ""
        return (
            f"no colour image on {assembler.topics.rgb!r} in the range {asked}{runs}: `start_s` and `end_s` "
            "are log time, in seconds from the log's start or as epoch seconds above 1e9"
        )


class _LogTimeOrder:
    """Frames of several cameras held until released in colour log-time order."""

    def __init__(self) -> None:
        self._heap: list[tuple[int, int, Frame]] = []
        self._count = itertools.count()  # ties keep the order frames came in

    def extend(self, frames: Iterable[Frame]) -> None:
        for frame in frames:
            heapq.heappush(self._heap, (frame.rgb_log_time_ns, next(self._count), frame))

    def release(self, bound_ns: int | None) -> Iterator[Frame]:
        """Frames logged at or before ``bound_ns`` (all for None)."""
        while self._heap and (bound_ns is None or self._heap[0][0] <= bound_ns):
            yield heapq.heappop(self._heap)[2]


def read_frames(log: LogLike, options: ReaderOptions | None = None) -> Iterator[Frame]:
    """Synchronised frames from a log, decoded ahead of the consumer in a thread.

    A shorthand for iterating a :class:`FrameReader`, whose :attr:`~FrameReader.report` (what was
    used and skipped) it does not give.

    Args:
        log: A path, or the parts of one split recording (read as one log, in time order).
        options: What to read and how; None: the defaults of :class:`ReaderOptions`.

    Yields:
        Each frame as it is assembled (of several cameras: in colour log-time order).

    Raises:
        UsageError: When the options name topics or cameras the log does not have.
        InputLogError: When the log cannot be read or no frame could be assembled.
    """
    yield from FrameReader(log, options)


def same_size_batches(items: Iterable[T], size: int) -> Iterator[list[T]]:
    """Consecutive items (frames, or anything with ``.rgb``) in groups of at most ``size``; a change
    of image size starts a new group, since encoders take one size per batch.

    Args:
        items: The items, in order.
        size: The most items in one group.

    Yields:
        Each group, in order; none is empty.
    """
    batch: list[T] = []
    for item in items:
        if batch and item.rgb.shape != batch[0].rgb.shape:
            yield batch
            batch = []
        batch.append(item)
        if len(batch) == size:
            yield batch
            batch = []
    if batch:
        yield batch


def size_groups(items: Sequence[_HasRgb], size: int) -> list[list[int]]:
    """Indices of ``items`` in groups of at most ``size`` items of one image size, each in order
    (frames of several cameras, mixed sizes: each size batched on its own)."""
    by_shape: dict[tuple[int, ...], list[list[int]]] = {}
    for i, item in enumerate(items):
        groups = by_shape.setdefault(item.rgb.shape, [[]])
        if len(groups[-1]) == size:
            groups.append([])
        groups[-1].append(i)
    return [group for groups in by_shape.values() for group in groups]


def windows(items: Iterable[T], size: int) -> Iterator[list[T]]:
    """Consecutive runs of ``size`` items (the last may be shorter)."""
    held: list[T] = []
    for item in items:
        held.append(item)
        if len(held) == size:
            yield held
            held = []
    if held:
        yield held


def mixed_size_batches(items: Iterable[T], size: int, window: int) -> Iterator[list[T]]:
    """Batches of at most ``size`` items of one image size, from each run of ``window`` consecutive
    items (frames of several cameras, of several sizes: each size batched on its own)."""
    for held in windows(items, window):
        yield from ([held[i] for i in group] for group in size_groups(held, size))


def camera_batches(items: Iterable[T], size: int, cameras: int) -> Iterator[list[T]]:
    """The model batches of a read: :func:`same_size_batches` for one camera; for several,
    :func:`mixed_size_batches` over runs of ``size`` frames per camera."""
    if cameras <= 1:
        return same_size_batches(items, size)
    return mixed_size_batches(items, size, size * cameras)

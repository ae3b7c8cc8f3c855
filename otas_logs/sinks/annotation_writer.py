"""The writer thread of an annotation run: passthrough copy, annotation messages, Rerun recording.

The model loop hands over one ``FrameAnnotation`` per frame through a bounded queue. Before writing
a frame's annotations the writer copies the input's messages up to that frame's log time, so the
output stays in log-time order and memory stays bounded.
"""

from __future__ import annotations

import contextlib
import queue
import threading
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

from otas_logs.errors import OtasError
from otas_logs.formats.annotated import AnnotationTopics, FrameAnnotation, frame_messages, overlay_message
from otas_logs.frames.records import Frame
from otas_logs.ros.typestore import ros2_typestore
from otas_logs.sinks.labelled_scans import LABELLED_SCAN_TYPE, labelled_scan_msg, labelled_topic
from otas_logs.sinks.rerun_recording import RerunRecording
from otas_logs.sources.log_input import LogLike
from otas_logs.sources.raw_messages import RawMessage, mcap_extras
from otas_logs.stages.point_labels import LabelledScan
from otas_logs.stages.prompting import PromptSet
from otas_logs.writers.mcap_file import VerbatimChunk
from otas_logs.writers.mcap_ros2 import Ros2McapWriter

__all__ = ["LANE_ANNOTATIONS", "LANE_INPUT", "LANE_TOKENS", "AnnotationWriter", "WriteCounts", "copy_extras"]

_DONE = object()
# Copied input, annotations and tokens never share a chunk: re-prompting copies the input's chunks
# whole, skips the old annotations' chunks without decompressing them and reads only the tokens.
LANE_INPUT, LANE_ANNOTATIONS, LANE_TOKENS = "input", "annotations", "tokens"


@dataclass(frozen=True)
class _ScanItem:
    labelled: LabelledScan
    log_time_ns: int


@dataclass
class WriteCounts:
    passthrough: int = 0
    annotations: dict[str, int] = field(default_factory=dict)


class AnnotationWriter:
    """Consumes ``(frame, annotation, similarity_dxd)`` items on its own thread."""

    def __init__(
        self,
        mcap: Ros2McapWriter,
        passthrough: Iterator[RawMessage | VerbatimChunk],
        *,
        topics: AnnotationTopics | Mapping[str, AnnotationTopics],
        prompts: PromptSet | None,
        language_model: str,
        recording: RerunRecording | None,
        keep_topic: Callable[[str], bool],
        on_frame: Callable[[], None],
        queue_size: int = 8,
        write_tokens: bool = True,
        scan_topics: tuple[str, ...] = (),
    ) -> None:
        # camera name -> its topics (FrameAnnotation.camera picks); one camera's take every frame
        self.topics = {"": topics} if isinstance(topics, AnnotationTopics) else dict(topics)
        self.mcap, self.prompts = mcap, prompts
        self.language_model, self.recording = language_model, recording
        self.keep_topic, self.on_frame = keep_topic, on_frame
        self.counts = WriteCounts()
        self._passthrough = passthrough
        self._pending: RawMessage | VerbatimChunk | None = None
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=queue_size)
        self._error: BaseException | None = None
        self._aborted = False
        self._thread = threading.Thread(target=self._run, name="otas-writer", daemon=True)
        self.write_tokens = write_tokens
        self._store = ros2_typestore()
        declared = [d for t in self.topics.values() for d in t.declarations(tokens=write_tokens)]
        self._types = dict(declared)
        self._tokens = {t.tokens for t in self.topics.values()}
        declared += [(labelled_topic(t), LABELLED_SCAN_TYPE) for t in scan_topics]
        self._types = dict(declared)
        for topic, type_name in declared:
            mcap.add_topic(topic, type_name)
        self._thread.start()

    def submit(
        self,
        frame: Frame | None,
        annotation: FrameAnnotation,
        similarity_dxd: Any,
        chunk: VerbatimChunk | None = None,
    ) -> None:
        """Queue one frame. A ``chunk`` from :meth:`chunk_for`, made on the caller's thread, shares
        the work; without one the messages are built here."""
        self._put((frame, annotation, similarity_dxd, chunk))

    def submit_scan(self, labelled: LabelledScan, log_time_ns: int) -> None:
        """Queue a labelled scan, written at ``log_time_ns`` (no earlier than what was submitted)."""
        self._put(_ScanItem(labelled, log_time_ns))

    def _put(self, item: object) -> None:
        self._raise_if_failed()
        while True:  # a bounded put that notices a writer failure instead of blocking forever
            try:
                self._queue.put(item, timeout=0.5)
                return
            except queue.Full:
                self._raise_if_failed()

    def close(self) -> WriteCounts:
        """Write the rest of the input, wait for the thread, re-raise its error if any."""
        if self._thread.is_alive():
            self._queue.put(_DONE)
            self._thread.join()
        self._raise_if_failed()
        return self.counts

    def abort(self) -> None:
        """Stop without copying the rest (after a failure elsewhere); a no-op after close."""
        if not self._thread.is_alive():
            return
        self._aborted = True
        self._drain()
        with contextlib.suppress(queue.Full):
            self._queue.put_nowait(_DONE)
        self._thread.join(timeout=10.0)

    def _raise_if_failed(self) -> None:
        if self._error is not None:
            if isinstance(self._error, OtasError):
                raise self._error
            raise RuntimeError(f"writer failed: {self._error}") from self._error

    def _run(self) -> None:
        try:
            while True:
                item = self._queue.get()
                if item is _DONE:
                    if not self._aborted:
                        self._copy_until(None)
                    return
                if isinstance(item, _ScanItem):
                    self._write_scan(item)
                else:
                    self._write(*item)
        except BaseException as err:  # handed to the model loop, which re-raises it
            self._error = err
            self._drain()  # unblock a producer waiting on a full queue

    def _drain(self) -> None:
        while True:
            try:
                self._queue.get_nowait()
            except queue.Empty:
                return

    def messages_for(
        self, annotation: FrameAnnotation, *, overlay: bool = True
    ) -> list[tuple[str, bytes | memoryview]]:
        """A frame's messages, serialised (callable on the producer's thread, to share the work)."""
        built = frame_messages(
            annotation,
            self.topics_of(annotation),
            self.prompts,
            self.language_model,
            tokens=self.write_tokens,
            overlay=overlay,
        )
        return self._serialised(built)

    def topics_of(self, annotation: FrameAnnotation) -> AnnotationTopics:
        if len(self.topics) == 1:
            return next(iter(self.topics.values()))
        return self.topics[annotation.camera]

    def chunk_for(self, annotation: FrameAnnotation) -> VerbatimChunk:
        """A frame's masks and similarity maps as one compressed chunk, built on the caller's thread;
        the writer adds the overlay. Re-prompting shares its work between two threads this way."""
        messages = self.messages_for(annotation, overlay=False)
        return self.mcap.encode_chunk(messages, log_time_ns=annotation.log_time_ns)

    def _serialised(self, built: list[tuple[str, Any]]) -> list[tuple[str, bytes | memoryview]]:
        # serialize_cdr's buffers are the messages' own (no copy): megabytes per frame
        return [(topic, self._store.serialize_cdr(msg, self._types[topic])) for topic, msg in built]

    def _write(
        self,
        frame: Frame | None,
        annotation: FrameAnnotation,
        similarity_dxd: Any,
        chunk: VerbatimChunk | None,
    ) -> None:
        self._copy_until(annotation.log_time_ns)
        if chunk is None:
            messages = self.messages_for(annotation)
        else:  # the caller's chunk of class topics, then the overlay: the JPEG is this thread's share
            self.mcap.write_chunk(chunk)
            for channel_id, entries in chunk.index.items():
                topic = self.mcap.topic_of(channel_id)
                self.counts.annotations[topic] = self.counts.annotations.get(topic, 0) + len(entries)
            overlay = overlay_message(annotation, self.topics_of(annotation), self.prompts)
            messages = self._serialised(overlay)
        for topic, data in messages:
            lane = LANE_TOKENS if topic in self._tokens else LANE_ANNOTATIONS
            self.mcap.write_raw(topic, data, log_time_ns=annotation.log_time_ns, lane=lane)
            self.counts.annotations[topic] = self.counts.annotations.get(topic, 0) + 1
        if self.recording is not None and frame is not None:
            self.recording.log_frame(frame, annotation.labels, similarity_dxd)
        self.on_frame()

    def _write_scan(self, item: _ScanItem) -> None:
        self._copy_until(item.log_time_ns)
        scan = item.labelled.scan
        topic = labelled_topic(scan.topic)
        data = self._store.serialize_cdr(
            labelled_scan_msg(scan.cloud, item.labelled.labels), LABELLED_SCAN_TYPE
        )
        self.mcap.write_raw(topic, data, log_time_ns=item.log_time_ns, lane=LANE_ANNOTATIONS)
        self.counts.annotations[topic] = self.counts.annotations.get(topic, 0) + 1
        if self.recording is not None:
            self.recording.log_scan(item.labelled)

    def _copy_until(self, log_time_ns: int | None) -> None:
        """Copy input messages logged at or before ``log_time_ns`` (all of them for None)."""
        while not self._aborted:
            if self._pending is None:
                self._pending = next(self._passthrough, None)
                if self._pending is None:
                    return
            raw = self._pending
            if log_time_ns is not None and raw.log_time_ns > log_time_ns:
                return
            self._pending = None
            if isinstance(raw, VerbatimChunk):  # pre-filtered by whoever read it
                self.mcap.write_chunk(raw)
                self.counts.passthrough += raw.message_count
                continue
            if not self.keep_topic(raw.channel.topic):
                continue
            if not self.mcap.has_topic(raw.channel.topic):
                self.mcap.add_foreign_topic(raw.channel)
            self.mcap.write_raw(
                raw.channel.topic,
                raw.data,
                log_time_ns=raw.log_time_ns,
                publish_time_ns=raw.publish_time_ns,
                sequence=raw.sequence,
                lane=LANE_INPUT,
            )
            self.counts.passthrough += 1


def copy_extras(mcap: Ros2McapWriter, source: LogLike, *, skip: frozenset[str] = frozenset()) -> None:
    """Copy the input's metadata and attachments, so the output stays a superset of the input."""
    metadata, attachments = mcap_extras(source)
    for record in metadata:
        if record.name not in skip:
            mcap.add_metadata(record.name, dict(record.metadata))
    for a in attachments:
        mcap.add_attachment(a.name, a.media_type, bytes(a.data), log_time_ns=a.log_time)

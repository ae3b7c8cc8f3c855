"""Reading an annotated MCAP back: :class:`AnnotatedLog` opens and checks it (provenance, cameras,
token topics); :class:`AnnotatedInput` makes one pass over it for ``prompt`` and ``tune``: its token
frames, and its chunks for the copy.

The chunks are read once, in file order. A chunk of dropped topics only (the old annotations) is
skipped without decompressing it; a chunk of kept topics only is handed to the writer verbatim; a
mixed one (logs written before chunks were kept apart) is split into its kept messages. Colour
images and tokens are decoded from the chunks on the way.
"""

from __future__ import annotations

import queue
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from otas_logs.errors import InputLogError, InputNotFoundError, NotAnnotatedError, shown
from otas_logs.formats.annotated import TOKENS_TOPIC, TOKENS_TYPE, alignment_from_tokens, is_tokens_topic
from otas_logs.formats.annotated_cameras import StoredCamera, check_token_topics, stored_cameras
from otas_logs.formats.provenance import Provenance, read_provenance
from otas_logs.frames.buffers import stamp_of
from otas_logs.ros.typestore import decode_stored
from otas_logs.sources import images
from otas_logs.sources.mcap_chunks import ChunkMessage, SummaryRecords, iter_chunks, require_summary
from otas_logs.sources.raw_messages import RawChannel, RawMessage
from otas_logs.stages.alignment import FrameAlignment
from otas_logs.storage.urls import Location
from otas_logs.writers.mcap_file import VerbatimChunk

__all__ = ["AnnotatedInput", "AnnotatedLog", "CopyFeed", "TokenFrame", "require_tokens", "same_shape_groups"]

_END = object()


@dataclass(frozen=True)
class TokenFrame:
    stamp_ns: int
    log_time_ns: int
    frame_id: str
    alignment: FrameAlignment
    image_size: tuple[int, int]  # (width, height)
    rgb: np.ndarray | None  # None: the colour image is not in the log
    camera: str = ""  # the camera's name (StoredCamera.name) whose tokens these are

    def rgb_or_black(self) -> np.ndarray:
        width, height = self.image_size
        return self.rgb if self.rgb is not None else np.zeros((height, width, 3), dtype=np.uint8)


def same_shape_groups(frames: Sequence[TokenFrame]) -> list[tuple[tuple[int, int], list[int]]]:
    """``((width, height), indices)`` of the frames whose tokens stack (same image size, grid and
    cluster count), in first-seen order: each group is scored as one batch."""
    keys: dict[tuple, list[int]] = {}
    for i, f in enumerate(frames):
        keys.setdefault((f.image_size, f.alignment.labels.shape, f.alignment.pooled.shape), []).append(i)
    return [(key[0], members) for key, members in keys.items()]


class CopyFeed:
    """What the writer thread copies, in file order: put by the reading loop, iterated by the writer.

    Unbounded on purpose: the writer only takes items up to the frames already submitted, so the
    reader must never wait for it; a batch of frames bounds what is queued."""

    def __init__(self) -> None:
        self._queue: queue.SimpleQueue = queue.SimpleQueue()

    def put(self, item: RawMessage | VerbatimChunk) -> None:
        self._queue.put(item)

    def close(self) -> None:
        self._queue.put(_END)

    def __iter__(self) -> Iterator[RawMessage | VerbatimChunk]:
        while (item := self._queue.get()) is not _END:
            yield item


@dataclass(frozen=True)
class AnnotatedLog:
    """An annotated MCAP, opened: its provenance, its cameras (as the provenance lists them, each
    with its token topic in the log) and its channels."""

    path: Location
    provenance: Provenance
    cameras: tuple[StoredCamera, ...]
    channels: Mapping[int, RawChannel]
    message_counts: Mapping[int, int] | None  # per channel id, from the statistics record (if any)

    @classmethod
    def open(cls, path: Location) -> AnnotatedLog:
        """Open ``path``: one-line errors for a missing file, one that is not an annotated MCAP, and
        a provenance that does not describe the log."""
        if isinstance(path, Path) and not path.exists():  # a missing object: the summary's read says so
            raise InputNotFoundError(f"{path}: log not found")
        summary = require_summary(path)  # read once: provenance, channels and counts are all in it
        provenance = read_provenance(path, summary=summary)
        cameras = tuple(stored_cameras(provenance, path))
        channels = _channels(summary)
        check_token_topics(cameras, (ch.topic for ch in channels.values()), path)
        return cls(path, provenance, cameras, channels, summary.message_counts)

    @property
    def topics(self) -> set[str]:
        return {ch.topic for ch in self.channels.values()}

    def reader(self, keep_topic: Callable[[str], bool]) -> AnnotatedInput:
        """One pass over the log, copying the topics ``keep_topic`` accepts."""
        return AnnotatedInput(self.path, keep_topic, channels=self.channels)

    def message_count(self, topic: str) -> int | None:
        """Messages on ``topic`` from the summary's statistics record; None when the file has none."""
        if self.message_counts is None:
            return None
        ids = [cid for cid, ch in self.channels.items() if ch.topic == topic]
        return sum(self.message_counts.get(cid, 0) for cid in ids) if ids else None


def require_tokens(path: Location) -> None:
    """Refuse a file that is no MCAP, or one without a camera's ``/otas/.../tokens``, before any
    model loads."""
    channels = require_summary(path).channels.values()
    if not any(is_tokens_topic(ch.topic) for ch in channels):
        raise NotAnnotatedError(f"{path}: no {TOKENS_TOPIC} topic (run otas-logs annotate first)")


class AnnotatedInput:
    """The channels of an annotated MCAP (from its summary) and which of them are copied."""

    def __init__(
        self,
        path: Location,
        keep_topic: Callable[[str], bool],
        *,
        channels: Mapping[int, RawChannel] | None = None,
    ) -> None:
        self.path = path
        self.channels = dict(channels) if channels is not None else _channels(require_summary(path))
        self.kept = frozenset(cid for cid, ch in self.channels.items() if keep_topic(ch.topic))
        self._ids = {ch.topic: cid for cid, ch in self.channels.items()}
        self._decode = _SchemaDecoders()

    def channel_id(self, topic: str | None) -> int | None:
        return self._ids.get(topic) if topic is not None else None

    def token_batches(
        self,
        feed: CopyFeed,
        cameras: Sequence[StoredCamera],
        size: int,
        expected: tuple[str, int],
        *,
        check_rgb: bool = False,
    ) -> Iterator[list[TokenFrame]]:
        """Token frames of ``cameras`` in batches of ``size``, in log order; every chunk up to a
        batch's last frame is in the feed before the batch is yielded. annotate logs a frame's
        tokens at its image's log time.

        Chunks with tokens are CRC-checked, and with ``check_rgb`` (refinement, which reads the
        images) chunks with colour images too; chunks copied verbatim keep their CRC for later."""
        tokens = {cid: c for c in cameras if (cid := self.channel_id(c.tokens)) is not None}
        rgb_of = {cid: self.channel_id(c.rgb) for cid, c in tokens.items()}  # tokens id -> rgb id
        rgb_ids = {i for i in rgb_of.values() if i is not None}
        decoded = rgb_ids | set(tokens)
        checked = set(tokens) | (rgb_ids if check_rgb else set())
        images_by_log_time: dict[int, dict[int, ChunkMessage]] = {i: {} for i in rgb_ids}
        batch: list[TokenFrame] = []
        for chunk in iter_chunks(self.path):
            ids = chunk.channel_ids
            if ids is not None and ids.isdisjoint(self.kept | decoded):
                continue  # old annotations: never decompressed
            opened = chunk.open(validate_crc=ids is None or not ids.isdisjoint(checked))
            if opened.only_messages and all(m.channel_id in self.kept for m in opened.messages):
                feed.put(VerbatimChunk(chunk.chunk, opened.index()))
            else:
                for m in opened.messages:
                    if m.channel_id in self.kept:
                        feed.put(self._raw(m))
            for m in opened.messages:
                if m.channel_id in images_by_log_time:
                    held = images_by_log_time[m.channel_id]
                    held[m.log_time_ns] = m
                    while len(held) > 16:  # tokens follow their image closely
                        del held[next(iter(held))]
                elif m.channel_id in tokens:
                    rgb_id = rgb_of[m.channel_id]
                    held = images_by_log_time[rgb_id] if rgb_id is not None else {}
                    image = held.pop(m.log_time_ns, None)
                    batch.append(self._token_frame(m, tokens[m.channel_id], image, expected))
                    if len(batch) == size:
                        yield batch
                        batch = []
        if batch:
            yield batch

    def _raw(self, m: ChunkMessage) -> RawMessage:
        return RawMessage(
            self.channels[m.channel_id], m.log_time_ns, m.publish_time_ns, m.sequence, bytes(m.data)
        )

    def _token_frame(
        self,
        m: ChunkMessage,
        camera: StoredCamera,
        image: ChunkMessage | None,
        expected: tuple[str, int],
    ) -> TokenFrame:
        where = f"{self.path}: {camera.tokens} at log time {m.log_time_ns}"
        msg: Any = decode_stored(bytes(m.data), TOKENS_TYPE, where)
        if (msg.language_model, int(msg.embed_dim)) != expected:
            raise InputLogError(
                f"{self.path}: {camera.tokens} holds {msg.embed_dim}-d vectors of "
                f"{shown(msg.language_model)}; "
                f"the text encoder is {expected[0]!r} ({expected[1]}-d): use the encoder that annotated"
            )
        stamp = stamp_of(msg)
        alignment, width, height = alignment_from_tokens(msg, where)
        rgb = None
        if image is not None:
            image_stamp, rgb = self._decode.rgb(self._raw(image))
            rgb = rgb if image_stamp == stamp and rgb.shape[:2] == (height, width) else None
        size = (width, height)
        return TokenFrame(stamp, m.log_time_ns, msg.header.frame_id, alignment, size, rgb, camera.name)


def _channels(summary: SummaryRecords) -> dict[int, RawChannel]:
    return {
        cid: RawChannel.from_mcap(ch, summary.schemas.get(ch.schema_id))
        for cid, ch in summary.channels.items()
    }


class _SchemaDecoders:
    """Decode camera messages with the schema stored in the file (ROS 1-derived ones keep seq)."""

    def __init__(self) -> None:
        from mcap_ros2.decoder import DecoderFactory  # noqa: PLC0415

        self._factory = DecoderFactory()
        self._decoders: dict[tuple[str, bytes], Callable[[bytes], Any] | None] = {}

    def rgb(self, raw: RawMessage) -> tuple[int, np.ndarray]:
        from mcap.records import Schema  # noqa: PLC0415

        ch = raw.channel
        key = (ch.schema_name, ch.schema_data)
        if key not in self._decoders:
            schema = Schema(id=1, name=ch.schema_name, encoding=ch.schema_encoding, data=ch.schema_data)
            self._decoders[key] = self._factory.decoder_for(ch.message_encoding, schema)
        decoder = self._decoders[key]
        if decoder is None:
            raise InputLogError(f"{ch.topic}: cannot decode {ch.schema_name} ({ch.message_encoding})")
        msg = decoder(raw.data)
        stamp = stamp_of(msg)
        if ch.schema_name.endswith("CompressedImage"):
            return stamp, images.compressed_to_rgb(msg)
        return stamp, images.image_to_rgb(msg)

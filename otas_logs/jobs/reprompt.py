"""``otas-logs prompt``: new prompts over an annotated log, from its ``/otas/tokens`` alone.

No DINO or CLIP image pass: each frame's stored label map and pooled vectors are scored against
the new prompts with the text encoder, then upsampled and thresholded exactly as ``annotate`` does.
Everything else of the input is copied; its old mask, similarity, label and overlay topics are
replaced by the new ones.
"""

from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from otas_logs.config.preset import Preset
from otas_logs.errors import InputLogError, InputNotFoundError, UsageError
from otas_logs.frames.buffers import stamp_of
from otas_logs.jobs.annotate import PROVENANCE_RECORD, copy_extras
from otas_logs.jobs.provenance import metadata_record, run_provenance
from otas_logs.jobs.writer import AnnotationWriter, WriteCounts
from otas_logs.models.preprocess import to_image_batch
from otas_logs.models.protocols import MaskRefiner, TextEncoder
from otas_logs.progress import frame_progress
from otas_logs.ros.typestore import ros2_typestore
from otas_logs.sinks.annotations import (
    PREFIX,
    TOKENS_TOPIC,
    TOKENS_TYPE,
    AnnotationTopics,
    FrameAnnotation,
    alignment_from_tokens,
)
from otas_logs.sinks.atomic import atomic_output, check_output_path
from otas_logs.sinks.mcap_ros2 import Ros2McapWriter
from otas_logs.sources import images
from otas_logs.sources.raw_messages import RawMessage, iter_raw_messages
from otas_logs.stages.alignment import FrameAlignment
from otas_logs.stages.pipeline import score_alignment
from otas_logs.stages.prompting import PromptSet
from otas_logs.stages.refine import refine_labels

__all__ = ["PromptReport", "PromptRequest", "read_provenance", "reprompt"]


@dataclass(frozen=True)
class PromptRequest:
    annotated: Path
    out: Path
    overwrite: bool = False
    batch_size: int = 32
    passthrough: bool = True  # False: only the camera stream, the tokens and the new annotations


@dataclass
class PromptReport:
    out: Path
    frames: int = 0
    seconds: float = 0.0
    counts: WriteCounts = field(default_factory=WriteCounts)

    def describe(self) -> str:
        fps = self.frames / self.seconds if self.seconds else 0.0
        return (
            f"re-prompted {self.frames} frames in {self.seconds:.2f} s ({fps:.1f} frames/s)\n"
            f"wrote {self.out}: {self.counts.passthrough} messages copied, "
            f"{sum(self.counts.annotations.values())} new annotation messages"
        )


@dataclass(frozen=True)
class _TokenFrame:
    stamp_ns: int
    log_time_ns: int
    frame_id: str
    alignment: FrameAlignment
    image_size: tuple[int, int]  # (width, height)
    rgb: np.ndarray | None  # None: the colour image is not in the log

    def rgb_or_black(self) -> np.ndarray:
        width, height = self.image_size
        return self.rgb if self.rgb is not None else np.zeros((height, width, 3), dtype=np.uint8)


def reprompt(
    request: PromptRequest,
    preset: Preset,
    text: TextEncoder,
    prompts: PromptSet,
    *,
    weights: str,
    refiner: MaskRefiner | None = None,
) -> PromptReport:
    if not request.annotated.exists():
        raise InputNotFoundError(f"{request.annotated}: log not found")
    if request.out.resolve() == request.annotated.resolve():
        raise UsageError(f"{request.out}: output would overwrite the input log")
    check_output_path(request.out, overwrite=request.overwrite)
    source = read_provenance(request.annotated)
    rgb_topic = source.get("reader_topics", {}).get("rgb")
    random = weights == "random"
    provenance = {
        **run_provenance(command="prompt", preset=preset, prompts=prompts, random_weights=random),
        "language_model": getattr(text, "model_id", ""),
        "refiner_model": refiner.model_id if refiner is not None else "none",
        "weights": weights,
        "random_weights": random,
        "input_file": request.annotated.name,
        "reader_topics": source.get("reader_topics"),
        "source_provenance": source,
    }
    topics = AnnotationTopics.for_prompts(prompts)
    camera = {rgb_topic, source.get("reader_topics", {}).get("camera_info"), TOKENS_TOPIC}

    def keep(topic: str) -> bool:
        if not request.passthrough:
            return topic in camera
        return topic == TOKENS_TOPIC or not topic.startswith(PREFIX + "/")

    report = PromptReport(out=request.out)
    start = time.perf_counter()
    with contextlib.ExitStack() as stack:
        tmp = stack.enter_context(atomic_output(request.out, overwrite=request.overwrite))
        stream = stack.enter_context(open(tmp, "wb"))
        advance = stack.enter_context(frame_progress(None, "prompt"))
        mcap = Ros2McapWriter(stream)
        writer = AnnotationWriter(
            mcap,
            iter_raw_messages(request.annotated),
            topics=topics,
            prompts=prompts,
            language_model=getattr(text, "model_id", ""),
            recording=None,
            keep_topic=keep,
            on_frame=advance,
            write_tokens=False,
        )
        stack.callback(writer.abort)
        expected = (getattr(text, "model_id", ""), int(getattr(text, "embed_dim", 0)))
        for batch in _token_batches(request.annotated, rgb_topic, request.batch_size, expected):
            for tf, (labels, sim) in zip(batch, _score(batch, prompts, text, refiner), strict=True):
                annotation = FrameAnnotation(
                    tf.stamp_ns, tf.log_time_ns, tf.frame_id, tf.rgb_or_black(), tf.alignment, labels, sim
                )
                writer.submit(
                    None, annotation, None, writer.messages_for(annotation)
                )  # built here: 2 threads
            report.frames += len(batch)
        if report.frames == 0:
            raise InputLogError(f"{request.annotated}: no {TOKENS_TOPIC} messages (annotate the log first)")
        report.counts = writer.close()
        copy_extras(mcap, request.annotated, skip=frozenset({PROVENANCE_RECORD}))
        mcap.add_metadata(PROVENANCE_RECORD, metadata_record(provenance))
        mcap.finish()
    report.seconds = time.perf_counter() - start
    return report


def _score(
    batch: list[_TokenFrame], prompts: PromptSet, text: TextEncoder, refiner: MaskRefiner | None = None
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Group frames of one size and grid, score them together (the same math as annotate).

    With a refiner, only frames with at least one non-empty class mask are encoded and refined.
    """
    out: list[tuple[np.ndarray, np.ndarray] | None] = [None] * len(batch)
    groups: dict[tuple, list[int]] = {}
    for i, tf in enumerate(batch):
        groups.setdefault((tf.image_size, tf.alignment.labels.shape, tf.alignment.pooled.shape), []).append(i)
    for (size, _, _), members in groups.items():
        labels = torch.from_numpy(np.stack([batch[i].alignment.labels for i in members]).astype(np.int64))
        pooled = torch.from_numpy(np.stack([batch[i].alignment.pooled for i in members]))
        scored = score_alignment(labels, pooled, prompts, text, image_size=(size[1], size[0]))
        label_maps = scored.labels
        if refiner is not None:
            label_maps = _refine(label_maps, scored.full, [batch[i].rgb for i in members], refiner)
        label_np, full = label_maps.cpu().numpy(), scored.full.cpu().numpy()
        for j, i in enumerate(members):
            out[i] = (label_np[j], full[j])
    return out  # type: ignore[return-value]


def _refine(
    labels: torch.Tensor, full: torch.Tensor, rgbs: list[np.ndarray | None], refiner: MaskRefiner
) -> torch.Tensor:
    # frames without their colour image cannot be refined and keep the upsampled masks
    need = [j for j in range(labels.shape[0]) if rgbs[j] is not None and bool((labels[j] > 0).any())]
    if not need:
        return labels
    images = to_image_batch([rgbs[j] for j in need], full.device)
    embedding = refiner.embed(images)  # one encoding per frame that needs it, shared by its classes
    refined = labels.clone()
    index = torch.tensor(need)
    refined[index] = refine_labels(labels[index], full[index], refiner, embedding)
    return refined


def _token_batches(
    path: Path, rgb_topic: str | None, size: int, expected: tuple[str, int]
) -> Iterator[list[_TokenFrame]]:
    """Tokens with their colour frames. annotate logs a frame's tokens at its image's log time, so
    the image is found by log time and decoded only then; at most a few images are held."""
    store = ros2_typestore()
    decode = _SchemaDecoders()
    images_by_log_time: dict[int, RawMessage] = {}
    batch: list[_TokenFrame] = []
    for raw in iter_raw_messages(path):
        topic = raw.channel.topic
        if rgb_topic is not None and topic == rgb_topic:
            images_by_log_time[raw.log_time_ns] = raw
            while len(images_by_log_time) > 16:  # tokens follow their image closely in log time
                del images_by_log_time[next(iter(images_by_log_time))]
            continue
        if topic != TOKENS_TOPIC:
            continue
        msg = store.deserialize_cdr(raw.data, TOKENS_TYPE)
        if (msg.language_model, int(msg.embed_dim)) != expected:
            raise InputLogError(
                f"{path}: {TOKENS_TOPIC} holds {msg.embed_dim}-d vectors of {msg.language_model!r}; "
                f"the text encoder is {expected[0]!r} ({expected[1]}-d): use the encoder that annotated"
            )
        stamp = stamp_of(msg)
        alignment, width, height = alignment_from_tokens(msg)
        rgb = None
        image = images_by_log_time.pop(raw.log_time_ns, None)
        if image is not None:
            image_stamp, rgb = decode.rgb(image)
            rgb = rgb if image_stamp == stamp and rgb.shape[:2] == (height, width) else None
        batch.append(
            _TokenFrame(stamp, raw.log_time_ns, msg.header.frame_id, alignment, (width, height), rgb)
        )
        if len(batch) == size:
            yield batch
            batch = []
    if batch:
        yield batch


class _SchemaDecoders:
    """Decode camera messages with the schema stored in the file (ROS 1-derived ones keep seq)."""

    def __init__(self) -> None:
        from mcap_ros2.decoder import DecoderFactory  # noqa: PLC0415

        self._factory = DecoderFactory()
        self._decoders: dict[tuple[str, bytes], object] = {}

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
        msg = decoder(raw.data)  # type: ignore[operator]
        stamp = stamp_of(msg)
        if ch.schema_name.endswith("CompressedImage"):
            return stamp, images.compressed_to_rgb(msg)
        return stamp, images.image_to_rgb(msg)


def read_provenance(path: Path) -> dict:
    """The ``otas_provenance`` record of an annotated MCAP, JSON values decoded."""
    from mcap.reader import make_reader  # noqa: PLC0415

    try:
        with open(path, "rb") as stream:
            for record in make_reader(stream).iter_metadata():
                if record.name == PROVENANCE_RECORD:
                    return {k: _maybe_json(v) for k, v in record.metadata.items()}
    except Exception as err:  # mcap raises several types for damaged files
        raise InputLogError(f"{path}: cannot read its metadata ({err})") from err
    raise InputLogError(f"{path}: not an otas-logs annotated MCAP (no {PROVENANCE_RECORD} metadata)")


def _maybe_json(value: str) -> object:
    try:
        return json.loads(value)
    except ValueError:
        return value

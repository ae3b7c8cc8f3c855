"""The cameras of an annotated log, as its provenance records them.

``annotate`` writes a ``cameras`` list: for each camera its name (``camera``, as ``info`` prints
it), the prefix of its annotation topics (``annotations``: ``/otas`` for a single camera,
``/otas/<camera>`` for several) and the topics the reader read for it (``rgb``, ``depth``,
``camera_info``, ``pose``; as ``map`` records its cameras). Consumers (``prompt``, ``tune``,
``label``, ``eval``) find each camera's tokens and colour images from it. Logs made before cameras
were recorded have one camera, whose reader topics are the provenance's ``reader_topics`` and whose
annotations are ``/otas/...``.
The record is input: its shape is checked and a bad value is one line naming the key.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from otas_logs.errors import InputLogError, UsageError, described
from otas_logs.formats.annotated import PREFIX, AnnotationTopics, camera_segment, is_tokens_topic
from otas_logs.formats.provenance import stored_reader_topics, topic_roles
from otas_logs.stages.prompting import PromptSet
from otas_logs.storage.urls import Location

__all__ = [
    "MAX_CAMERAS",
    "StoredCamera",
    "cameras_provenance",
    "check_token_topics",
    "choose_camera",
    "stored_cameras",
]

MAX_CAMERAS = 64  # a record listing more is not one annotate wrote


@dataclass(frozen=True)
class StoredCamera:
    name: str  # "" in logs made before cameras were recorded
    prefix: str  # "/otas" or "/otas/<camera segment>"
    reader_topics: dict[str, str | None]

    @property
    def segment(self) -> str:
        return self.prefix.removeprefix(PREFIX).strip("/")

    @property
    def tokens(self) -> str:
        return f"{self.prefix}/tokens"

    @property
    def rgb(self) -> str | None:
        return self.reader_topics.get("rgb")

    def topics(self, prompts: PromptSet | None) -> AnnotationTopics:
        """This camera's annotation topics for ``prompts`` (re-prompting writes them)."""
        return AnnotationTopics.for_prompts(prompts, self.segment)

    def label(self) -> str:
        return self.name or "the camera"


def cameras_provenance(
    cameras: Sequence[Any], topics: Mapping[str, AnnotationTopics]
) -> list[dict[str, Any]]:
    """The ``cameras`` record of an annotation run; ``cameras``: the reader's resolved topics."""
    return [
        {"camera": c.camera, "annotations": topics[c.camera].prefix, **c.sources.__dict__} for c in cameras
    ]


def stored_cameras(provenance: Mapping[str, Any], path: Location) -> list[StoredCamera]:
    """The cameras an annotated log holds, in the order annotate listed them."""
    value = provenance.get("cameras")
    reader_topics = stored_reader_topics(provenance, path)  # checked even beside the cameras
    if value is None:  # older logs: one camera, plain /otas/ names
        return [StoredCamera("", PREFIX, reader_topics)]
    if not isinstance(value, list) or not 1 <= len(value) <= MAX_CAMERAS:
        raise InputLogError(
            f"{path}: provenance 'cameras' must list 1 to {MAX_CAMERAS} cameras, got {described(value)}"
        )
    out = [_camera(entry, i, path) for i, entry in enumerate(value)]
    for key, what in ((lambda c: c.name, "name"), (lambda c: c.prefix, "annotations prefix")):
        seen = [key(c) for c in out]
        if len(set(seen)) != len(seen):
            raise InputLogError(f"{path}: provenance 'cameras' repeats a camera {what}")
    if len(out) > 1 and any(c.prefix == PREFIX for c in out):
        raise InputLogError(
            f"{path}: provenance 'cameras': several cameras, one with the plain {PREFIX} topics"
        )
    return out


def _camera(entry: object, i: int, path: Location) -> StoredCamera:
    where = f"{path}: provenance 'cameras'[{i}]"
    if not isinstance(entry, dict) or not {"camera", "annotations"} <= set(entry):
        raise InputLogError(f"{where} must name its camera and annotations, got {described(entry)}")
    name, prefix = entry["camera"], entry["annotations"]
    if not isinstance(name, str) or not isinstance(prefix, str):
        raise InputLogError(f"{where}: camera and annotations must be text")
    segment = prefix.removeprefix(PREFIX + "/")
    if prefix != PREFIX and (not prefix.startswith(PREFIX + "/") or camera_segment(segment) != segment):
        raise InputLogError(f"{where}: annotations {prefix!r:.80} is not {PREFIX} or {PREFIX}/<camera>")
    roles = {k: v for k, v in entry.items() if k not in ("camera", "annotations")}
    return StoredCamera(name, prefix, topic_roles(roles, path, f"'cameras'[{i}]"))


def check_token_topics(cameras: Sequence[StoredCamera], topics: Iterable[str], path: Location) -> None:
    """The log's token topics are its cameras': a tokens topic that no camera of the provenance
    names would be dropped unseen, and a camera whose tokens are missing would be skipped."""
    present = {t for t in topics if is_tokens_topic(t)}
    named = {c.tokens: c for c in cameras}
    stray = sorted(present - set(named))
    if stray:
        listed = ", ".join(c.label() for c in cameras)
        raise InputLogError(
            f"{path}: {stray[0]} holds tokens of no camera its provenance names ({listed}): "
            "the provenance does not describe this log"
        )
    for tokens, camera in named.items():
        if tokens not in present:
            raise InputLogError(
                f"{path}: provenance names camera {camera.label()} with tokens {tokens}, which the log "
                "does not have"
            )


def choose_camera(cameras: Sequence[StoredCamera], camera: str | None, path: Location) -> list[StoredCamera]:
    """The cameras a consumer works on: ``None`` or ``all`` every one, else the one named."""
    if camera is None or camera == "all":
        return list(cameras)
    chosen = [c for c in cameras if camera in (c.name, c.segment)]
    if not chosen:
        listed = ", ".join(c.label() for c in cameras)
        raise UsageError(
            f"{path}: `camera` {camera!r} is not a camera of the annotated log (cameras: {listed})"
        )
    return chosen

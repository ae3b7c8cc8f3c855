"""The ``/otas/...`` topics of an annotated log and the ROS 2 messages of one frame.

Every message carries the source image's header stamp and camera frame_id; the writer gives it the
source image's log time.
- ``/otas/<class>/mask``: sensor_msgs/Image mono8, 255 inside the class, image resolution;
- ``/otas/<class>/similarity``: sensor_msgs/Image 32FC1, the normalised score map, image resolution;
- ``/otas/labels``: sensor_msgs/Image mono8 class index (0 background), multi-class runs only;
- ``/otas/overlay/compressed``: sensor_msgs/CompressedImage jpeg, the masks over the frame;
- ``/otas/tokens``: otas_msgs/msg/TokenClusters, the frame's label map and pooled vectors.
A run over several cameras puts each camera's topics under ``/otas/<camera>/`` (``<camera>`` the
camera's namespace, see :func:`camera_segment`): ``/otas/<camera>/<class>/mask``, ...,
``/otas/<camera>/tokens``. One camera keeps the names above.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from otas_logs.config.preset import MAX_CLUSTERS, MAX_GRID_SIZE
from otas_logs.errors import InputLogError, UsageError
from otas_logs.formats.overlay import overlay_jpeg
from otas_logs.ros import messages as msgs
from otas_logs.ros.typestore import ros2_typestore
from otas_logs.sources.images import MAX_IMAGE_PIXELS
from otas_logs.stages.alignment import FrameAlignment
from otas_logs.stages.prompting import PromptSet

__all__ = [
    "IMAGE_TYPE",
    "PREFIX",
    "TOKENS_TOPIC",
    "TOKENS_TYPE",
    "AnnotationTopics",
    "FrameAnnotation",
    "alignment_from_tokens",
    "camera_keys",
    "camera_segment",
    "camera_topics",
    "frame_messages",
    "is_tokens_topic",
    "overlay_message",
    "tokens_msg",
    "tokens_problem",
]

PREFIX = "/otas"  # every topic otas-logs adds lives under it
TOKENS_TOPIC = f"{PREFIX}/tokens"
TOKENS_TYPE = "otas_msgs/msg/TokenClusters"
IMAGE_TYPE = "sensor_msgs/msg/Image"
COMPRESSED_TYPE = "sensor_msgs/msg/CompressedImage"
MAX_EMBED_DIM = 4096  # CLIP ViT-B/16: 512; the largest CLIP models: 1280


def camera_segment(camera: str) -> str:
    """A camera's name (its namespace, e.g. ``/zed/zed_node``) as the topic segment of its
    annotations (``zed/zed_node``): each component a ROS name token ([A-Za-z0-9_], not starting
    with a digit); the root namespace is ``camera``."""
    parts = [re.sub(r"[^A-Za-z0-9_]+", "_", p).strip("_") for p in camera.split("/")]
    parts = [f"c_{p}" if p[0].isdigit() else p for p in parts if p]
    return "/".join(parts) or "camera"


def is_tokens_topic(topic: str) -> bool:
    """Whether ``topic`` is a camera's tokens topic (``/otas/tokens``, ``/otas/<camera>/tokens``)."""
    return topic.startswith(PREFIX + "/") and topic.endswith("/tokens")


def camera_keys(cameras: Iterable[str]) -> dict[str, str]:
    """Each camera's name as one path component (a Rerun entity, a dataset folder): its segment
    with ``/`` as ``_`` (``/zed/zed_node`` -> ``zed_zed_node``), made unique with ``_2``, ``_3``..."""
    out: dict[str, str] = {}
    for name in cameras:
        base = camera_segment(name).replace("/", "_")
        key, n = base, 2
        while key in out.values():
            key, n = f"{base}_{n}", n + 1
        out[name] = key
    return out


@dataclass(frozen=True)
class AnnotationTopics:
    class_names: tuple[str, ...]
    multi_class: bool
    camera: str = ""  # "": the one camera's topics under /otas/; else its segment (camera_segment)

    @classmethod
    def for_prompts(cls, prompts: PromptSet | None, camera: str = "") -> AnnotationTopics:
        if prompts is None:
            return cls((), False, camera)
        return cls(prompts.class_names, prompts.multi_class, camera)

    @property
    def prefix(self) -> str:
        return f"{PREFIX}/{self.camera}" if self.camera else PREFIX

    def mask(self, name: str) -> str:
        return f"{self.prefix}/{name}/mask"

    def similarity(self, name: str) -> str:
        return f"{self.prefix}/{name}/similarity"

    @property
    def labels(self) -> str:
        return f"{self.prefix}/labels"

    @property
    def overlay(self) -> str:
        return f"{self.prefix}/overlay/compressed"

    @property
    def tokens(self) -> str:
        return f"{self.prefix}/tokens"

    def declarations(self, *, tokens: bool = True) -> list[tuple[str, str]]:
        """(topic, type) of every topic an annotation run writes, in a stable order."""
        out = []
        for name in self.class_names:
            out += [(self.mask(name), IMAGE_TYPE), (self.similarity(name), IMAGE_TYPE)]
        if self.multi_class:
            out.append((self.labels, IMAGE_TYPE))
        if self.class_names:
            out.append((self.overlay, COMPRESSED_TYPE))
        if tokens:
            out.append((self.tokens, TOKENS_TYPE))
        return out


def camera_topics(prompts: PromptSet | None, cameras: Iterable[str]) -> dict[str, AnnotationTopics]:
    """Each camera's annotation topics: one camera keeps the plain ``/otas/`` names, several are
    kept apart by their segments. Two cameras whose segments (or topics) coincide are an error."""
    names = list(cameras)
    if len(names) == 1:
        return {names[0]: AnnotationTopics.for_prompts(prompts)}
    out = {name: AnnotationTopics.for_prompts(prompts, camera_segment(name)) for name in names}
    owner: dict[str, str] = {}
    for name, topics in out.items():
        for topic, _type in topics.declarations():
            if topic in owner:
                raise UsageError(
                    f"cameras {owner[topic]} and {name} would both write {topic}: "
                    "annotate them in separate runs with `camera` NAME"
                )
            owner[topic] = name
    return out


@dataclass(frozen=True)
class FrameAnnotation:
    """What one frame's annotation messages are made from."""

    stamp_ns: int
    log_time_ns: int
    frame_id: str
    rgb: np.ndarray  # (H, W, 3) uint8
    alignment: FrameAlignment
    labels: np.ndarray | None  # (H, W) uint8, None without prompts
    similarity: np.ndarray | None  # (C, H, W) float32 normalised, image resolution
    camera: str = ""  # the frame's camera (Frame.camera): which camera's topics it is written to


def tokens_msg(
    stamp_ns: int, frame_id: str, alignment: FrameAlignment, *, image_size: tuple[int, int], model: str
) -> Any:
    """A TokenClusters message; ``image_size`` is (width, height) of the source image."""
    width, height = image_size
    pooled = np.ascontiguousarray(alignment.pooled, dtype=np.float32)
    return ros2_typestore().types[TOKENS_TYPE](
        header=msgs.header_msg(stamp_ns, frame_id),
        image_width=width,
        image_height=height,
        grid_size=alignment.grid_size,
        clusters=pooled.shape[0],
        embed_dim=pooled.shape[1],
        labels=np.ascontiguousarray(alignment.labels, dtype=np.uint8).reshape(-1),
        pooled=pooled.reshape(-1),
        language_model=model,
    )


def alignment_from_tokens(msg: Any, where: str) -> tuple[FrameAlignment, int, int]:
    """A decoded TokenClusters message -> (alignment, image width, image height), after checking
    what the schema promises (a stored record is input: a file copied half-way, edited or crafted);
    a violation is one :class:`InputLogError` starting with ``where`` (the file, topic, time)."""
    problem = tokens_problem(msg)
    if problem is not None:
        raise InputLogError(f"{where}: {problem}")
    d, k, e = int(msg.grid_size), int(msg.clusters), int(msg.embed_dim)
    labels = np.asarray(msg.labels, dtype=np.uint8).reshape(d, d)
    pooled = np.asarray(msg.pooled, dtype=np.float32).reshape(k, e)
    return FrameAlignment(labels=labels, pooled=pooled), int(msg.image_width), int(msg.image_height)


def tokens_problem(msg: Any) -> str | None:
    """What is wrong with a TokenClusters message, or None. Sizes are checked before anything is
    allocated from them: the image size sizes every similarity map made from the tokens."""
    d, k, e = int(msg.grid_size), int(msg.clusters), int(msg.embed_dim)
    width, height = int(msg.image_width), int(msg.image_height)
    limits = (
        (1 <= d <= MAX_GRID_SIZE, f"grid_size {d} is not in 1..{MAX_GRID_SIZE}"),
        (1 <= k <= MAX_CLUSTERS, f"clusters {k} is not in 1..{MAX_CLUSTERS}"),
        (1 <= e <= MAX_EMBED_DIM, f"embed_dim {e} is not in 1..{MAX_EMBED_DIM}"),
        (width >= 1 and height >= 1, f"image size {width}x{height} is empty"),
        (
            width * height <= MAX_IMAGE_PIXELS,
            f"image size {width}x{height} is over {MAX_IMAGE_PIXELS} pixels",
        ),
        (len(msg.labels) == d * d, f"{len(msg.labels)} labels for a {d}x{d} grid"),
        (len(msg.pooled) == k * e, f"{len(msg.pooled)} pooled values for {k} clusters of {e}"),
    )
    for ok, problem in limits:
        if not ok:
            return problem
    labels = np.asarray(msg.labels)
    if int(labels.max()) >= k:
        return f"cluster label {int(labels.max())} where there are {k} clusters"
    if not np.isfinite(np.asarray(msg.pooled, dtype=np.float32)).all():
        return "pooled vectors that are not finite"
    return None


def frame_messages(
    a: FrameAnnotation,
    topics: AnnotationTopics,
    prompts: PromptSet | None,
    language_model: str,
    *,
    tokens: bool = True,
    overlay: bool = True,
) -> list[tuple[str, Any]]:
    """The (topic, message) pairs of one annotated frame (``tokens=False``: re-prompting keeps them;
    ``overlay=False``: the caller draws it with :func:`overlay_message`, e.g. on another thread)."""
    height, width = a.rgb.shape[:2]
    out: list[tuple[str, Any]] = []
    if prompts is not None and a.labels is not None and a.similarity is not None:
        for i, name in enumerate(topics.class_names):
            mask = (a.labels == i + 1).view(np.uint8) * np.uint8(255)
            out.append((topics.mask(name), msgs.image_msg(a.stamp_ns, a.frame_id, mask, "mono8")))
            sim = a.similarity[i].astype(np.float32, copy=False)
            out.append((topics.similarity(name), msgs.image_msg(a.stamp_ns, a.frame_id, sim, "32FC1")))
        if topics.multi_class:
            out.append((topics.labels, msgs.image_msg(a.stamp_ns, a.frame_id, a.labels, "mono8")))
        if overlay:
            out += overlay_message(a, topics, prompts)
    if tokens:
        msg = tokens_msg(
            a.stamp_ns, a.frame_id, a.alignment, image_size=(width, height), model=language_model
        )
        out.append((topics.tokens, msg))
    return out


def overlay_message(
    a: FrameAnnotation, topics: AnnotationTopics, prompts: PromptSet | None
) -> list[tuple[str, Any]]:
    """The frame's ``/otas/overlay/compressed`` message (none without prompts)."""
    if prompts is None or a.labels is None:
        return []
    jpeg = overlay_jpeg(a.rgb, a.labels, [c.color for c in prompts.classes])
    return [(topics.overlay, msgs.compressed_image_msg(a.stamp_ns, a.frame_id, jpeg, "jpeg"))]

"""The first messages of each image topic: the encoding and frame, which tell what the topic
carries, and the first header stamps, which tell whether the driver's clock can be used.

Names alone cannot tell depth from colour (an OAK-D writes its depth to ``stereo/image_raw``),
so the topic pairing looks at what the first message says. Reading stops once every image topic
gave its first few stamps, or after a bounded number of image messages (a topic that starts late
is then judged by its name alone, and says so).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, replace
from typing import Any

from otas_logs.errors import OtasError
from otas_logs.ros.typestore import VIDEO_TYPE, normalize_type_name
from otas_logs.sources.log_input import LogLike, as_log_input
from otas_logs.sources.log_message import LogMessage
from otas_logs.sources.messages import MessageStream
from otas_logs.sources.read_window import ReadWindow
from otas_logs.sources.summary import IMAGE_TYPES, TopicSummary

__all__ = ["ImageProbe", "image_topics", "probe_images"]

_BUDGET = 512  # image messages read at most, whatever the number of topics
_STAMPS = 8  # header stamps kept per topic


@dataclass(frozen=True)
class ImageProbe:
    topic: str
    compressed: bool
    encoding: str  # Image.encoding, or CompressedImage.format ("16UC1; compressedDepth png")
    frame_id: str
    width: int | None = None  # None for compressed images: the header names no size
    height: int | None = None
    stamps_ns: tuple[int, ...] = ()  # the first few header stamps, in log order


def image_topics(topics: Iterable[TopicSummary]) -> list[str]:
    """Image topics, except our own annotations (``/otas/...``)."""
    return [
        t.topic
        for t in topics
        if normalize_type_name(t.type) in IMAGE_TYPES and not t.topic.startswith("/otas/")
    ]


def probe_images(
    log: LogLike, topics: Iterable[TopicSummary], window: ReadWindow | None = None
) -> dict[str, ImageProbe]:
    """What the first message of each image topic of ``log`` says (with ``window``, the first
    around it: what that read will see, and no more of a remote log fetched); a topic whose first
    message could not be read or decoded is left out (the reader reports it when it reads it)."""
    wanted = image_topics(topics)
    if not wanted:
        return {}
    probes: dict[str, ImageProbe] = {}
    stamps: dict[str, list[int]] = {}
    stream = iter(MessageStream(as_log_input(log), wanted, window))
    try:
        for read, message in enumerate(stream):
            topic = message.topic
            if topic not in probes:
                probe = _probe(topic, message.type_name, message)
                if probe is not None:
                    probes[topic], stamps[topic] = probe, list(probe.stamps_ns)
            elif len(stamps[topic]) < _STAMPS and (stamp := _stamp(message)) is not None:
                stamps[topic].append(stamp)
            full = len(probes) == len(wanted) and all(len(s) >= _STAMPS for s in stamps.values())
            if full or read >= _BUDGET:
                break
    except OtasError:
        pass  # a damaged log: what was probed stands; the read itself names the damage
    finally:
        close = getattr(stream, "close", None)
        if close is not None:
            close()
    return {t: replace(p, stamps_ns=tuple(stamps.get(t, ()))) for t, p in probes.items()}


def _header_ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _stamp(message: LogMessage) -> int | None:
    try:
        return _header_ns(message.decoded())
    except (OtasError, AttributeError, TypeError, ValueError):
        return None


def _probe(topic: str, type_name: str, message: LogMessage) -> ImageProbe | None:
    try:
        msg = message.decoded()
        frame_id = str(msg.header.frame_id)
        stamps = (_header_ns(msg),)
        if normalize_type_name(type_name) in ("sensor_msgs/CompressedImage", VIDEO_TYPE):
            return ImageProbe(topic, True, str(msg.format), frame_id, stamps_ns=stamps)
        return ImageProbe(topic, False, str(msg.encoding), frame_id, int(msg.width), int(msg.height), stamps)
    except (OtasError, AttributeError, TypeError, ValueError):
        return None

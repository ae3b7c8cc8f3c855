"""The cameras of a log: which image topics carry colour and which depth, and how they pair.

What a topic carries is told by its first message's encoding (``16UC1``, ``32FC1``, ``mono16``
and ``compressedDepth`` are depth), by its name only when no message was read. A colour stream
needs a camera info: the one whose namespace is the longest prefix of the stream's. Colour
streams with one optical frame are one camera (a ZED's ``rgb`` and ``left``), and the preferred
stream is kept: raw over compressed, rectified over raw, ``rgb``/``color`` over ``left``.

Each depth stream pairs with the colour camera it is closest to: the camera whose optical frame
it is in first (registered depth), then the one sharing the most leading namespace components
with it. A camera with several depth streams takes the registered one (same frame, or named
``aligned``/``registered``/``depth_to_rgb``). Every stream not used is listed with the reason,
so that the reader can name it in a warning rather than drop it silently.
"""

from __future__ import annotations

import posixpath
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, replace

from otas_logs.ros.typestore import normalize_type_name
from otas_logs.sources.image_probe import ImageProbe, image_topics
from otas_logs.sources.images import COLOUR_ENCODINGS, GREY_ENCODINGS
from otas_logs.sources.summary import CAMERA_INFO_TYPES, NOT_COLOUR_NAME, TopicSummary

__all__ = ["Camera", "CameraLayout", "ImageStream", "classify", "find_cameras", "info_for", "namespace"]

_DEPTH_ENCODINGS = frozenset({"16UC1", "32FC1", "mono16"})
# single-channel images in a depth encoding that are not depth (a ZED's 32FC1 confidence map)
_NOT_DEPTH = re.compile(
    r"disparity|semantic|label|mask|segment|class|instance|confidence|infra|/ir\b|thermal|normal",
    re.IGNORECASE,
)
_REGISTERED = re.compile(r"aligned|registered|depth_to_rgb|to_colou?r", re.IGNORECASE)
_COLOUR_NAME = re.compile(r"rgb|colou?r", re.IGNORECASE)
_SUFFIXES = ("/compressed", "/compressedDepth", "/theora", "/zstd")


@dataclass(frozen=True)
class ImageStream:
    topic: str
    kind: str  # "colour", "depth" or "other"
    why: str  # what told the kind: "encoding 16UC1", "named like depth (no message read)", ...
    frame_id: str | None  # None: no message read
    compressed: bool
    grey: bool = False  # mono8/8UC1: a camera of its own, or its colour twin's last choice


@dataclass(frozen=True)
class Camera:
    """One camera: the colour stream annotated, its camera info, and the depth paired with it."""

    name: str  # the namespace the camera's topics share, e.g. "/camera" or "/zed/zed_node"
    rgb: str
    camera_info: str
    frame_id: str | None
    depth: str | None
    depth_camera_info: str | None
    paired: tuple[str, ...]  # why the info and the depth were chosen, one phrase each


@dataclass(frozen=True)
class CameraLayout:
    cameras: tuple[Camera, ...]
    streams: tuple[ImageStream, ...]
    unused: tuple[tuple[str, str], ...]  # (topic, why it is not part of any camera)

    def camera_of(self, rgb: str) -> Camera | None:
        return next((c for c in self.cameras if c.rgb == rgb), None)

    def lines(self) -> list[str]:
        """What ``otas-logs info`` prints: each camera, why its topics pair, what is left out."""
        out = []
        for c in self.cameras:
            out.append(f"  {c.name}")
            out.append(f"    colour:      {c.rgb}")
            out.append(f"    depth:       {c.depth or '(none)'}")
            out.append(f"    camera info: {c.camera_info}")
            if c.depth_camera_info:
                out.append(f"    depth info:  {c.depth_camera_info}")
            frame = "(no message read)" if c.frame_id is None else c.frame_id or "(empty frame_id)"
            out.append(f"    frame:       {frame}")
            out += [f"    paired:      {why}" for why in c.paired]
        out += [f"  not read: {topic}: {why}" for topic, why in self.unused]
        return out or ["  (none found)"]

    def to_json(self) -> dict[str, object]:
        return {
            "cameras": [
                {"name": c.name, "rgb": c.rgb, "depth": c.depth, "camera_info": c.camera_info,
                 "depth_camera_info": c.depth_camera_info, "frame_id": c.frame_id, "paired": list(c.paired)}
                for c in self.cameras
            ],
            "images": [{"topic": s.topic, "kind": s.kind, "why": s.why} for s in self.streams],
            "not_read": [{"topic": t, "why": why} for t, why in self.unused],
        }  # fmt: skip


def namespace(topic: str) -> str:
    """The topic's folder, without the image_transport suffix: ``/a/b/image/compressed`` -> ``/a/b``."""
    for suffix in _SUFFIXES:
        topic = topic.removesuffix(suffix)
    return posixpath.dirname(topic)


def _parts(path: str) -> list[str]:
    return [p for p in path.split("/") if p]


def _common(a: str, b: str) -> int:
    """How many leading namespace components two topics share."""
    n = 0
    for x, y in zip(_parts(namespace(a)), _parts(namespace(b)), strict=False):
        if x != y:
            break
        n += 1
    return n


def info_for(image_topic: str, infos: Iterable[str]) -> str | None:
    """The camera info whose namespace is the longest prefix of the image topic's."""
    ns = namespace(image_topic)
    matches = [i for i in infos if ns == namespace(i) or ns.startswith(namespace(i).rstrip("/") + "/")]
    return max(matches, key=lambda i: len(namespace(i)), default=None)


def classify(topic: str, probe: ImageProbe | None) -> ImageStream:
    """Colour, depth or other, from the first message's encoding (by name without one)."""
    if probe is None:
        compressed = topic.endswith(_SUFFIXES)
        if re.search("depth", topic, re.IGNORECASE) and not _NOT_DEPTH.search(topic):
            kind = "depth"
        else:
            kind = "other" if NOT_COLOUR_NAME.search(topic) else "colour"
        return ImageStream(topic, kind, f"named like {kind} (no message read)", None, compressed)
    grey = not probe.compressed and probe.encoding.strip() in GREY_ENCODINGS
    return ImageStream(topic, _kind(topic, probe), _told_by(probe), probe.frame_id, probe.compressed, grey)


def _told_by(probe: ImageProbe) -> str:
    return f"{'format' if probe.compressed else 'encoding'} {probe.encoding.strip() or '(empty)'}"


def _kind(topic: str, probe: ImageProbe) -> str:
    encoding = probe.encoding.strip()
    if probe.compressed:
        low = encoding.lower()
        head = low.split(";")[0].strip()
        if "compresseddepth" in low or head in ("16uc1", "32fc1", "mono16"):
            return "other" if _NOT_DEPTH.search(topic) else "depth"
        return "other" if NOT_COLOUR_NAME.search(topic) else "colour"  # jpeg, png, video; grey too
    if encoding in _DEPTH_ENCODINGS:
        return "other" if _NOT_DEPTH.search(topic) else "depth"
    # what the decoder reads as colour, grey cameras included (preferred last within a camera)
    return "colour" if encoding in COLOUR_ENCODINGS and not NOT_COLOUR_NAME.search(topic) else "other"


def _colour_rank(stream: ImageStream, forced: str | None) -> tuple[object, ...]:
    t = stream.topic
    ns = namespace(t)
    named = not _COLOUR_NAME.search(ns)
    return (t != forced, stream.grey, stream.compressed, "rect" not in t, named, "right" in ns, t)


def _depth_rank(stream: ImageStream, camera_frame: str | None, forced: str | None) -> tuple[object, ...]:
    same_frame = bool(camera_frame) and stream.frame_id == camera_frame
    registered = same_frame or bool(_REGISTERED.search(stream.topic))
    return (stream.topic != forced, not registered, stream.compressed, stream.topic)


def _registered_phrase(depth: ImageStream, frame_id: str | None) -> str:
    if frame_id and depth.frame_id == frame_id:
        return f"in the colour frame {frame_id!r} (registered)"
    if _REGISTERED.search(depth.topic):
        return "named as registered to colour"
    return "not registered: reprojected with its own camera info and TF"


def find_cameras(
    topics: Iterable[TopicSummary],
    probes: Mapping[str, ImageProbe],
    *,
    rgb: str | None = None,
    depth: str | None = None,
) -> CameraLayout:
    """The cameras of a log; ``rgb``/``depth`` name streams that must win their camera."""
    summary = list(topics)
    infos = [t.topic for t in summary if normalize_type_name(t.type) in CAMERA_INFO_TYPES]
    streams = [classify(t, probes.get(t)) for t in image_topics(summary)]
    unused: list[tuple[str, str]] = []
    colour = [s for s in streams if s.kind == "colour" or s.topic == rgb]
    groups = _colour_groups(colour, infos, unused)
    chosen: list[tuple[ImageStream, str, list[str]]] = []
    for group in groups:
        group.sort(key=lambda s: _colour_rank(s, rgb))
        head = group[0]
        info = info_for(head.topic, infos)
        assert info is not None  # groups hold streams with a camera info only
        why = [f"camera info {info} (longest namespace prefix)"]
        for other in group[1:]:
            same = "same optical frame" if other.frame_id and other.frame_id == head.frame_id else "same info"
            unused.append(
                (other.topic, f"another stream of camera {head.topic} ({same}); `rgb_topic` uses it")
            )
        chosen.append((head, info, why))
    depths = [s for s in streams if (s.kind == "depth" or s.topic == depth) and s.topic != rgb]
    paired = _pair_depth(depths, [c[0] for c in chosen], depth, unused)
    cameras = []
    for head, info, why in chosen:
        mine = sorted(paired.get(head.topic, []), key=lambda s: _depth_rank(s, head.frame_id, depth))
        depth_stream = mine[0] if mine else None
        for other in mine[1:]:
            unused.append((other.topic, f"another depth of camera {head.topic}; `depth_topic` uses it"))
        depth_info = None
        if depth_stream is not None:
            how = _registered_phrase(depth_stream, head.frame_id)
            why.append(f"depth {depth_stream.topic} ({depth_stream.why}, {how})")
            depth_info = info_for(depth_stream.topic, infos)
        name = _camera_name(head.topic, depth_stream.topic if depth_stream else None)
        depth_topic = depth_stream.topic if depth_stream else None
        depth_info = depth_info if depth_info != info else None
        cameras.append(Camera(name, head.topic, info, head.frame_id, depth_topic, depth_info, tuple(why)))
    for s in streams:
        if s.kind == "other":
            unused.append((s.topic, f"not a colour or depth image ({s.why})"))
    return CameraLayout(_unique_names(cameras), tuple(streams), tuple(unused))


def _unique_names(cameras: list[Camera]) -> tuple[Camera, ...]:
    """Cameras in name order, each name once: a camera without depth that shares a name (a ZED's
    right view beside its rgb+depth camera) takes its colour stream's own namespace."""
    taken: set[str] = set()
    out = []
    for c in sorted(cameras, key=lambda c: (c.depth is None, c.name, c.rgb)):
        name = c.name if c.name not in taken else namespace(c.rgb)
        n = 2
        while name in taken:
            name, n = f"{namespace(c.rgb)}_{n}", n + 1
        taken.add(name)
        out.append(replace(c, name=name))
    return tuple(sorted(out, key=lambda c: c.name))


def _colour_groups(
    colour: list[ImageStream], infos: list[str], unused: list[tuple[str, str]]
) -> list[list[ImageStream]]:
    """Colour streams grouped into cameras: by camera info, then by a shared optical frame."""
    by_info: dict[str, list[ImageStream]] = {}
    for stream in colour:
        info = info_for(stream.topic, infos)
        if info is None:
            unused.append(
                (stream.topic, "colour with no camera info in its namespace; `camera_info_topic` names one")
            )
            continue
        by_info.setdefault(info, []).append(stream)
    groups = list(by_info.values())
    merged: list[list[ImageStream]] = []
    for group in groups:
        frames = {s.frame_id for s in group if s.frame_id}
        home = next((m for m in merged if frames & {s.frame_id for s in m if s.frame_id}), None)
        if home is None:
            merged.append(list(group))
        else:
            home.extend(group)
    return merged


def _pair_depth(
    depths: list[ImageStream], heads: list[ImageStream], forced: str | None, unused: list[tuple[str, str]]
) -> dict[str, list[ImageStream]]:
    """Each depth stream with the colour camera it is closest to; a tie between cameras leaves it
    unpaired (unless it was named with --depth and one camera is annotated)."""
    paired: dict[str, list[ImageStream]] = {}
    for d in depths:
        if not heads:
            unused.append((d.topic, "depth with no colour camera to pair with"))
            continue
        scores = {
            h.topic: (bool(h.frame_id) and d.frame_id == h.frame_id, _common(d.topic, h.topic)) for h in heads
        }
        best = max(scores.values())
        closest = [t for t, s in scores.items() if s == best]
        if len(closest) > 1 and d.topic != forced:
            unused.append((d.topic, f"depth as close to {' and '.join(closest)}; `depth_topic` pairs it"))
            continue
        paired.setdefault(closest[0], []).append(d)
    return paired


def _camera_name(rgb: str, depth: str | None) -> str:
    """The namespace the camera's colour and depth share, else the colour's without a stream word."""
    rgb_parts = _parts(namespace(rgb))
    if depth is not None:
        n = _common(rgb, depth)
        if n:
            return "/" + "/".join(rgb_parts[:n])
    words = ("color", "colour", "rgb", "left", "right", "image", "image_raw")
    if len(rgb_parts) > 1 and rgb_parts[-1].lower() in words:
        return "/" + "/".join(rgb_parts[:-1])
    return "/" + "/".join(rgb_parts)

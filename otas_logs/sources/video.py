"""Colour recorded as video (``foxglove_msgs/CompressedVideo``, ``foxglove.CompressedVideo``),
decoded with PyAV in stream order.

Each message is one frame (Foxglove's convention: H.264/H.265 in Annex B, no B-frames), so
every packet gives the frame stamped by its own message. A packet depends on those since the
last keyframe: before the selection starts, packets are only held from the last keyframe on
(never decoded), and decoding starts from that keyframe when the first selected frame comes.
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np

from otas_logs.errors import SchemaError, one_line

__all__ = ["VideoDecoder", "is_keyframe"]

_CODECS = {"h264": "h264", "h265": "hevc", "hevc": "hevc", "vp9": "vp9", "av1": "av1"}
_START_CODE = re.compile(b"\x00\x00\x01")
_MAX_HELD = 300  # packets since a keyframe; beyond (intra refresh, no IDR) every packet is decoded


def is_keyframe(codec: str, data: bytes) -> bool | None:
    """Whether an Annex B access unit starts a group (H.264 IDR, H.265 IRAP); None for codecs
    whose packets are not scanned here."""
    if codec not in ("h264", "hevc"):
        return None
    for match in _START_CODE.finditer(data):
        at = match.end()
        if at >= len(data):
            break
        if codec == "h264" and data[at] & 0x1F == 5:
            return True
        if codec == "hevc" and 16 <= (data[at] >> 1) & 0x3F <= 21:
            return True
    return False


class VideoDecoder:
    """One video topic: packets in stream order in, RGB frames out."""

    def __init__(self, topic: str) -> None:
        self.topic = topic
        self._codec_name: str | None = None
        self._context: Any = None
        self._held: list[bytes] = []  # since the last keyframe, before the selection
        self._started = False  # a keyframe was decoded: later packets decode
        self._decoding_all = False  # too long a group to hold: decode as the packets come

    def _codec(self, fmt: str) -> str:
        name = _CODECS.get(fmt.strip().lower())
        if name is None:
            raise SchemaError(f"{self.topic}: video format {fmt!r} (supported: {', '.join(sorted(_CODECS))})")
        if self._codec_name is None:
            import av  # noqa: PLC0415 - only video logs need PyAV

            self._codec_name, self._context = name, av.CodecContext.create(name, "r")
        elif name != self._codec_name:
            raise SchemaError(f"{self.topic}: video format changes from {self._codec_name} to {fmt!r}")
        return name

    def hold(self, fmt: str, data: bytes) -> None:
        """A packet before the selection: kept only if a selected frame may need it."""
        key = is_keyframe(self._codec(fmt), data)
        if key is None or self._decoding_all:  # not scanned, or past the bound: decode every packet
            if key is None or self._started or key:
                self._decode(data)
            return
        if key:
            self._held.clear()
        if key or self._held:
            self._held.append(data)
        if len(self._held) > _MAX_HELD:  # memory stays bounded; the decoder keeps the state
            for held in self._held:
                self._decode(held)
            self._held.clear()
            self._decoding_all = True

    def decode(self, fmt: str, data: bytes) -> np.ndarray | None:
        """The frame of this packet (RGB uint8), or None before the stream's first keyframe."""
        codec = self._codec(fmt)
        for held in self._held:
            self._decode(held)
        self._held.clear()
        if not self._started and is_keyframe(codec, data) is False:
            return None  # nothing to decode from yet
        return self._decode(data)

    def _decode(self, data: bytes) -> np.ndarray | None:
        import av  # noqa: PLC0415

        self._started = True
        try:
            frames = self._context.decode(av.Packet(data))
        except av.error.FFmpegError as err:
            raise SchemaError(
                f"{self.topic}: a {self._codec_name} packet does not decode ({one_line(err)})"
            ) from err
        if not frames:
            return None
        return frames[-1].to_ndarray(format="rgb24")

"""A fast decoder for ``tf2_msgs/msg/TFMessage`` in CDR, the most frequent message of most logs.

mcap_ros2's generic decoder spends about 20 µs on a one-transform TFMessage; on a long log whose
images are sparse (50 Hz TF, 1 Hz images) that is most of the read. The layout is fixed:
``sequence<TransformStamped>``, each a header (int32 sec, uint32 nanosec, string frame_id), a
string child_frame_id, then 7 float64 (translation, rotation), aligned as CDR aligns them
(relative to the data after the 4-byte encapsulation header). The channel's first message is
(with a transform) decoded by both decoders and compared: a definition this decoder does not
match keeps the generic one (``checked``).
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any, NamedTuple

from otas_logs.ros.typestore import normalize_type_name

__all__ = ["checked", "decode_tf_message", "for_type"]


class Time(NamedTuple):
    sec: int
    nanosec: int


class Header(NamedTuple):
    stamp: Time
    frame_id: str


class Vector3(NamedTuple):
    x: float
    y: float
    z: float


class Quaternion(NamedTuple):
    x: float
    y: float
    z: float
    w: float


class Transform(NamedTuple):
    translation: Vector3
    rotation: Quaternion


class TransformStamped(NamedTuple):
    header: Header
    child_frame_id: str
    transform: Transform


class TFMessage(NamedTuple):
    transforms: list[TransformStamped]


_FORMATS = {
    endian: (struct.Struct(endian + "I"), struct.Struct(endian + "iI"), struct.Struct(endian + "7d"))
    for endian in "<>"
}


def decode_tf_message(data: bytes | memoryview) -> TFMessage:
    """A TFMessage from its CDR bytes (encapsulation header included)."""
    if len(data) < 8 or data[0] != 0 or data[1] not in (0, 1):
        raise ValueError("not plain CDR")
    u32, time, doubles = _FORMATS["<" if data[1] == 1 else ">"]
    body = memoryview(data)[4:]
    (count,) = u32.unpack_from(body, 0)
    pos = 4
    transforms = []
    for _ in range(count):
        sec, nanosec = time.unpack_from(body, pos)
        frame_id, pos = _string(body, pos + 8, u32)
        child, pos = _string(body, pos, u32)
        pos += -pos % 8
        values = doubles.unpack_from(body, pos)
        pos += 56
        transforms.append(
            TransformStamped(
                Header(Time(sec, nanosec), frame_id),
                child,
                Transform(Vector3(*values[:3]), Quaternion(*values[3:])),
            )
        )
    if pos > len(body):
        raise ValueError("TFMessage runs past its data")
    return TFMessage(transforms)


def _string(body: memoryview, pos: int, u32: struct.Struct) -> tuple[str, int]:
    pos += -pos % 4
    (size,) = u32.unpack_from(body, pos)
    if size == 0 or pos + 4 + size > len(body):
        raise ValueError("a string runs past the data")
    return bytes(body[pos + 4 : pos + 3 + size]).decode(), pos + 4 + size


def _same(fast: TFMessage, generic: Any) -> bool:
    others = list(generic.transforms)
    if len(others) != len(fast.transforms):
        return False
    for a, b in zip(fast.transforms, others, strict=True):
        t, r = b.transform.translation, b.transform.rotation
        if (a.header.stamp.sec, a.header.stamp.nanosec, a.header.frame_id, a.child_frame_id) != (
            b.header.stamp.sec, b.header.stamp.nanosec, b.header.frame_id, b.child_frame_id,
        ) or tuple(a.transform.translation) + tuple(a.transform.rotation) != (
            t.x, t.y, t.z, r.x, r.y, r.z, r.w,
        ):  # fmt: skip
            return False
    return True


def for_type(type_name: str, generic: Callable[[bytes], Any]) -> Callable[[bytes], Any]:
    """The decoder of a CDR channel of ``type_name``: :func:`checked` for TFMessage, else ``generic``."""

    return checked(generic) if normalize_type_name(type_name) == "tf2_msgs/TFMessage" else generic


def checked(generic: Callable[[bytes], Any]) -> Callable[[bytes], Any]:
    """A TFMessage decoder: the fast one once it decoded the first message with a transform as
    ``generic`` did, else ``generic`` (a definition that differs from the standard one)."""
    state: dict[str, Callable[[bytes], Any]] = {}

    def decode(data: bytes) -> Any:
        chosen = state.get("decoder")
        if chosen is not None:
            return chosen(data)
        reference = generic(data)
        if not list(reference.transforms):
            return reference  # an empty message proves nothing about the layout: decide on the next
        try:
            agrees = _same(decode_tf_message(data), reference)
        except (ValueError, struct.error, UnicodeDecodeError):
            agrees = False
        state["decoder"] = decode_tf_message if agrees else generic
        return reference

    return decode

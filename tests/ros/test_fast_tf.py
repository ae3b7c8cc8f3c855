"""The fast TFMessage decoder reads what mcap_ros2 and rosbags read, and steps aside otherwise."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory
from rosbags.typesys import Stores, get_typestore

from otas_logs.ros.fast_tf import checked, decode_tf_message

STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types


def _message(rng: np.random.Generator, count: int):
    transforms = []
    for i in range(count):
        # frame names of every length mod 8: each shifts the alignment of what follows
        parent = "p" * int(rng.integers(0, 9)) + f"/{i}"
        child = "c" * int(rng.integers(1, 12))
        values = rng.normal(size=7) * 10.0 ** rng.integers(-6, 6, size=7)
        transforms.append(
            T["geometry_msgs/msg/TransformStamped"](
                header=T["std_msgs/msg/Header"](
                    stamp=T["builtin_interfaces/msg/Time"](
                        sec=int(rng.integers(-(2**31), 2**31)), nanosec=int(rng.integers(0, 10**9))
                    ),
                    frame_id=parent,
                ),
                child_frame_id=child,
                transform=T["geometry_msgs/msg/Transform"](
                    translation=T["geometry_msgs/msg/Vector3"](*values[:3]),
                    rotation=T["geometry_msgs/msg/Quaternion"](*values[3:]),
                ),
            )
        )
    return T["tf2_msgs/msg/TFMessage"](transforms=transforms)


def _flat(msg) -> list:
    return [
        (t.header.stamp.sec, t.header.stamp.nanosec, t.header.frame_id, t.child_frame_id,
         t.transform.translation.x, t.transform.translation.y, t.transform.translation.z,
         t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z, t.transform.rotation.w)
        for t in msg.transforms
    ]  # fmt: skip


@pytest.mark.parametrize("little_endian", [True, False])
def test_the_fast_decoder_reads_what_rosbags_and_mcap_ros2_read(little_endian):
    rng = np.random.default_rng(3)
    text = STORE.generate_msgdef("tf2_msgs/msg/TFMessage", ros_version=2)[0]
    generic = DecoderFactory().decoder_for(
        "cdr", Schema(id=1, name="tf2_msgs/msg/TFMessage", encoding="ros2msg", data=text.encode())
    )
    for count in (0, 1, 2, 5, 17):
        msg = _message(rng, count)
        data = bytes(STORE.serialize_cdr(msg, "tf2_msgs/msg/TFMessage", little_endian=little_endian))
        fast = decode_tf_message(data)
        assert _flat(fast) == _flat(msg)
        if little_endian:  # mcap_ros2 reads little-endian CDR only
            assert _flat(fast) == _flat(generic(data))


def test_a_truncated_message_is_an_error_and_another_definition_keeps_the_generic_decoder():
    msg = _message(np.random.default_rng(0), 2)
    data = bytes(STORE.serialize_cdr(msg, "tf2_msgs/msg/TFMessage"))
    with pytest.raises((ValueError, struct.error)):
        decode_tf_message(data[:-20])
    calls = []

    def different(raw):  # a log whose TFMessage definition is not the standard one
        calls.append(raw)
        return T["tf2_msgs/msg/TFMessage"](transforms=[])

    decode = checked(different)
    decode(data)
    decode(data)
    assert len(calls) == 2  # the fast decoder disagreed with it: never used
    standard = checked(lambda raw: STORE.deserialize_cdr(raw, "tf2_msgs/msg/TFMessage"))
    assert _flat(standard(data)) == _flat(msg) == _flat(standard(data))


def test_an_empty_first_message_does_not_decide_the_decoder():
    empty = bytes(STORE.serialize_cdr(T["tf2_msgs/msg/TFMessage"](transforms=[]), "tf2_msgs/msg/TFMessage"))
    full = bytes(STORE.serialize_cdr(_message(np.random.default_rng(1), 1), "tf2_msgs/msg/TFMessage"))
    calls = []

    def generic(raw):
        calls.append(raw)
        return STORE.deserialize_cdr(raw, "tf2_msgs/msg/TFMessage")

    decode = checked(generic)
    decode(empty)
    decode(full)  # decided here, with a transform to compare
    decode(full)
    assert calls == [empty, full]

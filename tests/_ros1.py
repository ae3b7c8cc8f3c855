"""ROS 1 logs as ROS 1 writes them: the sample drive's messages in the Noetic definitions
(``CameraInfo`` with ``D K R P``, headers with ``seq``), as a ``.bag`` and as ``ros1`` messages in MCAP."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any


def noetic_store() -> Any:
    """rosbags' Noetic type store, plus tf2_msgs/TFMessage (tf2_msgs is not in it)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    store.register(
        get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage")
    )
    return store


def noetic_messages(source: Path) -> Iterator[tuple[str, str, int, Any]]:
    """(topic, type, log time, Noetic message) of every message of a ROS 2 log, field for field."""
    from rosbags.convert.converter import migrate_message
    from rosbags.highlevel import AnyReader

    noetic = noetic_store()
    cache: dict = {}
    seq: dict[str, int] = {}
    with AnyReader([source]) as reader:
        for connection, timestamp, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            out = migrate_message(
                reader.typestore, noetic, connection.msgtype, connection.msgtype, cache, msg
            )
            header = getattr(out, "header", None)
            if header is not None:  # ROS 1 drivers count their messages
                header.seq = seq[connection.topic] = seq.get(connection.topic, -1) + 1
            yield connection.topic, connection.msgtype, timestamp, out


POSE_TOPICS = {
    "/pose": "geometry_msgs/msg/PoseStamped",
    "/amcl_pose": "geometry_msgs/msg/PoseWithCovarianceStamped",
    "/vicon": "geometry_msgs/msg/TransformStamped",
}


def with_pose_topics(messages: Iterator[tuple[str, str, int, Any]]) -> Iterator[tuple[str, str, int, Any]]:
    """Each ``/odom`` message also as PoseStamped, PoseWithCovarianceStamped and TransformStamped
    (the odometry's pose of its child frame, header and seq kept), built in the Noetic types."""
    types = noetic_store().types
    for topic, msgtype, timestamp, msg in messages:
        yield topic, msgtype, timestamp, msg
        if topic != "/odom":
            continue
        pose = msg.pose.pose
        p, q = pose.position, pose.orientation
        translation = types["geometry_msgs/msg/Vector3"](x=p.x, y=p.y, z=p.z)
        transform = types["geometry_msgs/msg/Transform"](translation=translation, rotation=q)
        built = {
            "/pose": types[POSE_TOPICS["/pose"]](header=msg.header, pose=pose),
            "/amcl_pose": types[POSE_TOPICS["/amcl_pose"]](header=msg.header, pose=msg.pose),
            "/vicon": types[POSE_TOPICS["/vicon"]](
                header=msg.header, child_frame_id=msg.child_frame_id, transform=transform
            ),
        }
        for name, pose_msg in built.items():
            yield name, POSE_TOPICS[name], timestamp, pose_msg


def write_noetic_bag(source: Path, out: Path, *, pose_topics: bool = False) -> Path:
    """The source recording in a ROS 1 bag; ``pose_topics``: with :func:`with_pose_topics`."""
    from rosbags.rosbag1 import Writer

    noetic = noetic_store()
    messages = noetic_messages(source)
    with Writer(out) as writer:
        connections: dict[str, Any] = {}
        for topic, msgtype, timestamp, msg in with_pose_topics(messages) if pose_topics else messages:
            if topic not in connections:
                connections[topic] = writer.add_connection(topic, msgtype, typestore=noetic)
            writer.write(connections[topic], timestamp, noetic.serialize_ros1(msg, msgtype))
    return out


def write_ros1_mcap(source: Path, out: Path, *, pose_topics: bool = False) -> Path:
    """ROS 1 messages in MCAP (profile ``ros1``, ``ros1msg`` schemas), as mcap's ROS 1 tools write."""
    from mcap.writer import Writer

    noetic = noetic_store()
    messages = noetic_messages(source)
    with open(out, "wb") as stream:
        writer = Writer(stream)
        writer.start(profile="ros1", library="tests")
        channels: dict[str, int] = {}
        for topic, msgtype, timestamp, msg in with_pose_topics(messages) if pose_topics else messages:
            if topic not in channels:
                text, _ = noetic.generate_msgdef(msgtype, ros_version=1)
                name = msgtype.replace("/msg/", "/")
                schema = writer.register_schema(name, "ros1msg", text.encode())
                channels[topic] = writer.register_channel(topic, "ros1", schema)
            writer.add_message(
                channels[topic], timestamp, bytes(noetic.serialize_ros1(msg, msgtype)), timestamp
            )
        writer.finish()
    return out

"""Logs in other containers, converted from the sample bag with rosbags."""

from __future__ import annotations

from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer as Rosbag1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Rosbag2Writer
from rosbags.typesys import Stores, get_typestore


@pytest.fixture(scope="session")
def sample_ros1_bag(sample_bag: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ros1") / "sample.bag"
    with AnyReader([sample_bag]) as reader, Rosbag1Writer(out) as writer:
        # the type store built from the bag's own definitions also yields their ROS 1 form
        connections = {
            c.id: writer.add_connection(c.topic, c.msgtype, typestore=reader.typestore)
            for c in reader.connections
        }
        for connection, timestamp, raw in reader.messages():
            writer.write(
                connections[connection.id], timestamp, reader.typestore.cdr_to_ros1(raw, connection.msgtype)
            )
    return out


def _ros2_bag(sample_bag: Path, out: Path, storage: StoragePlugin) -> Path:
    store = get_typestore(Stores.ROS2_HUMBLE)
    with AnyReader([sample_bag]) as reader, Rosbag2Writer(out, version=8, storage_plugin=storage) as writer:
        connections = {
            c.id: writer.add_connection(c.topic, c.msgtype, typestore=store) for c in reader.connections
        }
        for connection, timestamp, raw in reader.messages():
            writer.write(connections[connection.id], timestamp, raw)
    return out


@pytest.fixture(scope="session")
def sample_db3_folder(sample_bag: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _ros2_bag(sample_bag, tmp_path_factory.mktemp("ros2") / "sample_db3", StoragePlugin.SQLITE3)


@pytest.fixture(scope="session")
def sample_mcap_folder(sample_bag: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _ros2_bag(sample_bag, tmp_path_factory.mktemp("ros2") / "sample_mcap", StoragePlugin.MCAP)

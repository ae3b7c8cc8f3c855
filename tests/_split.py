"""One recording split over several files, the way recorders split it.

- ``rosbag record --split`` (ROS 1): ``run_0.bag, run_1.bag, ...``, each a complete bag with the
  connections it uses; latched ``/tf_static`` is recorded once, in the first part.
- ``ros2 bag record --max-bag-duration``: one folder, ``run_0.db3, run_1.db3`` (or ``.mcap``),
  and one ``metadata.yaml`` that lists every storage file.
- MCAP recorders: ``run_0.mcap, run_1.mcap``, each a complete indexed file with its own schemas.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any


def _ranges(source: Path, parts: int) -> list[tuple[int, int]]:
    """Equal log-time spans covering the source; the last one is closed."""
    from otas_logs.sources import inspect_log

    summary = inspect_log(source)
    start, end = summary.start_ns, summary.end_ns
    assert start is not None and end is not None
    step = (end - start) // parts + 1
    return [(start + i * step, start + (i + 1) * step) for i in range(parts)]


def _part_of(timestamp: int, ranges: list[tuple[int, int]]) -> int:
    return next(i for i, (lo, hi) in enumerate(ranges) if lo <= timestamp < hi)


def write_split_noetic_bags(source: Path, folder: Path, *, parts: int = 3, stem: str = "run") -> list[Path]:
    """``rosbag record --split`` of the source recording, in the Noetic definitions."""
    from rosbags.rosbag1 import Writer

    from tests._ros1 import noetic_messages, noetic_store

    noetic = noetic_store()
    ranges = _ranges(source, parts)
    folder.mkdir(parents=True, exist_ok=True)
    paths = [folder / f"{stem}_{i}.bag" for i in range(parts)]
    writers = [Writer(p) for p in paths]
    for w in writers:
        w.open()
    connections: list[dict[str, Any]] = [{} for _ in paths]
    for topic, msgtype, timestamp, msg in noetic_messages(source):
        i = _part_of(timestamp, ranges)
        if topic not in connections[i]:
            connections[i][topic] = writers[i].add_connection(topic, msgtype, typestore=noetic)
        writers[i].write(connections[i][topic], timestamp, noetic.serialize_ros1(msg, msgtype))
    for w in writers:
        w.close()
    return paths


def write_split_mcaps(source: Path, folder: Path, *, parts: int = 3, stem: str = "run") -> list[Path]:
    """The source MCAP split by log time into complete MCAP files, messages copied byte for byte."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    ranges = _ranges(source, parts)
    folder.mkdir(parents=True, exist_ok=True)
    paths = [folder / f"{stem}_{i}.mcap" for i in range(parts)]
    streams = [open(p, "wb") for p in paths]
    writers = [Writer(s) for s in streams]
    for w in writers:
        w.start(profile="ros2", library="tests split recorder")
    channels: list[dict[int, int]] = [{} for _ in paths]
    with open(source, "rb") as stream:
        for schema, channel, message in make_reader(stream).iter_messages(log_time_order=True):
            i = _part_of(message.log_time, ranges)
            if channel.id not in channels[i]:
                schema_id = writers[i].register_schema(schema.name, schema.encoding, schema.data)
                channels[i][channel.id] = writers[i].register_channel(
                    channel.topic, channel.message_encoding, schema_id, dict(channel.metadata)
                )
            writers[i].add_message(
                channels[i][channel.id],
                message.log_time,
                message.data,
                message.publish_time,
                message.sequence,
            )
    for i, (w, s) in enumerate(zip(writers, streams, strict=True)):
        # recorders repeat their own description in every part, and number the parts
        w.add_metadata("recorder", {"name": "tests split recorder", "robot": "sample"})
        w.add_metadata("split", {"part": str(i)})
        w.finish()
        s.close()
    return paths


def write_split_rosbag2(source: Path, out: Path, *, storage: str = "sqlite3", parts: int = 3) -> Path:
    """A rosbag2 folder with ``parts`` storage files and one metadata.yaml, as ``ros2 bag`` splits."""
    import yaml
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Rosbag2Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
    ranges = _ranges(source, parts)
    scratch = out.with_name(out.name + ".parts")
    folders = [scratch / f"{out.name}_{i}" for i in range(parts)]
    writers = [Rosbag2Writer(f, version=8, storage_plugin=plugin) for f in folders]
    for w in writers:
        w.open()
    with AnyReader([source]) as reader:
        # every part declares every topic, as ros2 bag does when it opens the next file
        connections = [
            {c.id: w.add_connection(c.topic, c.msgtype, typestore=store) for c in reader.connections}
            for w in writers
        ]
        for connection, timestamp, raw in reader.messages():
            i = _part_of(timestamp, ranges)
            writers[i].write(connections[i][connection.id], timestamp, raw)
    for w in writers:
        w.close()
    out.mkdir(parents=True)
    infos = []
    for i, folder in enumerate(folders):
        info = yaml.safe_load((folder / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        (storage_file,) = info["relative_file_paths"]
        name = f"{out.name}_{i}{Path(storage_file).suffix}"
        shutil.move(folder / storage_file, out / name)
        infos.append((name, info))
    (out / "metadata.yaml").write_text(yaml.safe_dump(_joined_metadata(infos)))
    shutil.rmtree(scratch)
    return out


def _joined_metadata(infos: list[tuple[str, dict]]) -> dict:
    first = infos[0][1]
    start = min(i["starting_time"]["nanoseconds_since_epoch"] for _, i in infos if i["message_count"])
    end = max(
        i["starting_time"]["nanoseconds_since_epoch"] + i["duration"]["nanoseconds"]
        for _, i in infos
        if i["message_count"]
    )
    counts: dict[str, int] = {}
    for _, info in infos:
        for t in info["topics_with_message_count"]:
            counts[t["topic_metadata"]["name"]] = (
                counts.get(t["topic_metadata"]["name"], 0) + t["message_count"]
            )
    topics = [
        {**t, "message_count": counts[t["topic_metadata"]["name"]]}
        for t in first["topics_with_message_count"]
    ]
    files = [
        {
            "path": name,
            "starting_time": info["starting_time"],
            "duration": info["duration"],
            "message_count": info["message_count"],
        }
        for name, info in infos
    ]
    joined = {
        **first,
        "relative_file_paths": [name for name, _ in infos],
        "files": files,
        "starting_time": {"nanoseconds_since_epoch": start},
        "duration": {"nanoseconds": end - start},
        "message_count": sum(i["message_count"] for _, i in infos),
        "topics_with_message_count": topics,
    }
    return {"rosbag2_bagfile_information": joined}

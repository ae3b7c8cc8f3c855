"""Reading back the MCAP files the job tests write, and the CLI arguments they share."""

from __future__ import annotations

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

RANDOM = ["--weights", "random", "--device", "cpu", "--no-refine"]
ROAD_TREE = '[[class]]\nname = "road"\nprompts = ["road"]\n[[class]]\nname = "tree"\nprompts = ["tree"]\n'
CAMERA = "/camera/color/image_raw"


def header_ns(header):
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def decoded(path, topics=None):
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        return list(reader.iter_decoded_messages(topics=topics))


def raw(path):
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        return [(c.topic, m.log_time, m.publish_time, bytes(m.data)) for _, c, m in reader.iter_messages()]


def metadata(path):
    with open(path, "rb") as stream:
        return {m.name: dict(m.metadata) for m in make_reader(stream).iter_metadata()}


def road_tree_classes(folder):
    """A --classes file with the classes road and tree, in ``folder``."""
    path = folder / "classes.toml"
    path.write_text(ROAD_TREE)
    return path


def label_dataset(bag, folder, *args):
    """``otas-logs label`` of one log into ``folder/ds`` with road and tree, random weights."""
    from otas_logs.cli import main

    out = folder / "ds"
    classes = road_tree_classes(folder)
    assert main(["label", str(bag), "-o", str(out), "--classes", str(classes), *args, *RANDOM]) == 0
    return out

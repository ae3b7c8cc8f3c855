"""Reading back the MCAP files the job tests write, and the CLI arguments they share."""

from __future__ import annotations

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

RANDOM = ["--weights", "random", "--device", "cpu", "--no-refine"]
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

"""Every way the MCAP specification lets a writer lay out a file reads the same messages: the
conformance corpus's variants (chunked or not, chunk and message indexes, statistics, summary
offsets, channels and schemas repeated in the summary or only inside the chunks), written here
with the mcap library's own writer."""

from __future__ import annotations

import itertools
import struct

import pytest
from mcap.reader import make_reader
from mcap.writer import IndexType, Writer

from otas_logs.errors import InputLogError
from otas_logs.sources.inspect import inspect_log
from otas_logs.sources.messages import open_message_stream

FLAGS = ("rch", "rsh", "st", "sum", "chx", "mx")
VARIANTS = [dict(zip(FLAGS, bits, strict=True)) for bits in itertools.product([True, False], repeat=6)]


def _cdr_string(text: str) -> bytes:
    raw = text.encode() + b"\0"
    return b"\0\1\0\0" + struct.pack("<I", len(raw)) + raw


def _write(path, v, *, chunk_size=64, topics=("/a", "/b")):
    index = IndexType.NONE
    if v["chx"]:
        index |= IndexType.CHUNK
    if v["mx"]:
        index |= IndexType.MESSAGE
    with open(path, "wb") as stream:
        writer = Writer(
            stream, index_types=index, repeat_channels=v["rch"], repeat_schemas=v["rsh"],
            use_statistics=v["st"], use_summary_offsets=v["sum"], chunk_size=chunk_size,
        )  # fmt: skip
        writer.start("ros2", "test")
        schema = writer.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
        channels = [writer.register_channel(t, "cdr", schema) for t in topics]
        for i in range(10):  # the second topic's channel is first defined in a later chunk
            for channel, topic in zip(channels, topics, strict=True):
                if channel == channels[0] or i >= 5:
                    writer.add_message(channel, i * 10, _cdr_string(f"{topic} {i}"), i * 10)
        writer.finish()
    return path


@pytest.mark.parametrize("v", VARIANTS, ids=["-".join(f for f in FLAGS if v[f]) or "bare" for v in VARIANTS])
def test_every_layout_reads_every_message(tmp_path, v):
    path = _write(tmp_path / "v.mcap", v)
    summary = inspect_log(path)
    assert {t.topic: t.count for t in summary.topics} == {"/a": 10, "/b": 5}
    texts = [m.decoded().data for m in open_message_stream(path, ["/b"])]
    assert texts == [f"/b {i}" for i in range(5, 10)]
    assert len(list(open_message_stream(path, ["/a", "/b"]))) == 15


def test_a_chunk_index_naming_a_channel_no_chunk_defines_is_still_refused(tmp_path):
    """Channels only in the chunks, and an index that names one the chunks never define."""
    v = dict.fromkeys(FLAGS, True) | {"rch": False}
    path = _write(tmp_path / "v.mcap", v, chunk_size=1 << 20)  # one chunk
    data = path.read_bytes()
    # channel 2's entry in the chunk index is renamed channel 9, which no record defines
    with open(path, "rb") as stream:
        index = make_reader(stream).get_summary().chunk_indexes[0]
    start, length = index.chunk_start_offset, index.chunk_length
    old = struct.pack("<HQ", 2, index.message_index_offsets[2])
    new = struct.pack("<HQ", 9, index.message_index_offsets[2])
    summary_at = data.index(b"\x08", start + length + index.message_index_length)
    tail = data[summary_at:].replace(old, new, 1)
    assert tail != data[summary_at:]
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(data[:summary_at] + tail)
    with pytest.raises(InputLogError, match="names channel id 9, which the file does not define"):
        list(open_message_stream(damaged, ["/a"]))

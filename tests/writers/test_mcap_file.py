"""The record-level MCAP writer: lanes, verbatim chunks, and files mcap's readers accept."""

from __future__ import annotations

import io

import pytest
from mcap.reader import NonSeekingReader, SeekingReader
from mcap.records import Chunk
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType

from otas_logs.sources.mcap_chunks import iter_chunks
from otas_logs.writers.mcap_file import McapFileWriter, VerbatimChunk


def _writer(stream, **kwargs):
    w = McapFileWriter(stream, **kwargs)
    w.start(profile="", library="test")
    schema = w.add_schema("test/Msg", "ros2msg", b"int32 x")
    return w, schema


def _messages(data: bytes, *, seeking: bool):
    reader_type = SeekingReader if seeking else NonSeekingReader
    reader = reader_type(io.BytesIO(data), validate_crcs=True)
    return [(c.topic, m.log_time, bytes(m.data)) for _, c, m in reader.iter_messages()]


def _chunks(data: bytes):
    records = StreamReader(io.BytesIO(data), emit_chunks=True).records
    return [r for r in records if isinstance(r, Chunk)]


@pytest.mark.parametrize("compression", [CompressionType.LZ4, CompressionType.ZSTD, CompressionType.NONE])
def test_lanes_never_share_a_chunk_and_readers_get_every_message(compression):
    stream = io.BytesIO()
    w, schema = _writer(stream, compression=compression)
    a, b = w.add_channel("/a", "cdr", schema, {}), w.add_channel("/b", "cdr", schema, {"k": "v"})
    sent = []
    for t, (channel, topic, lane) in enumerate(
        [(a, "/a", "x"), (a, "/a", "x"), (b, "/b", "y"), (a, "/a", "x")]
    ):
        payload = bytes([t]) * (t + 3)
        w.add_message(channel, log_time=10 + t, publish_time=10 + t, sequence=t, data=payload, lane=lane)
        sent.append((topic, 10 + t, payload))
    w.add_metadata("m", {"key": "value"})
    w.finish()
    data = stream.getvalue()
    chunks = _chunks(data)
    assert [sorted({r.channel_id for r in breakup_chunk(c)}) for c in chunks] == [[a], [b], [a]]
    assert _messages(data, seeking=True) == sent == _messages(data, seeking=False)
    summary = SeekingReader(io.BytesIO(data)).get_summary()
    assert summary.statistics.channel_message_counts == {a: 3, b: 1}
    assert (summary.statistics.message_start_time, summary.statistics.message_end_time) == (10, 13)
    assert summary.channels[b].metadata == {"k": "v"} and len(summary.chunk_indexes) == 3
    metadata = list(SeekingReader(io.BytesIO(data)).iter_metadata())
    assert [(m.name, m.metadata) for m in metadata] == [("m", {"key": "value"})]


def test_a_full_chunk_is_closed_at_the_size_limit():
    stream = io.BytesIO()
    w, schema = _writer(stream, chunk_size=100)
    ch = w.add_channel("/a", "cdr", schema, {})
    for t in range(5):
        w.add_message(ch, log_time=t, publish_time=t, sequence=0, data=b"x" * 60)
    w.finish()
    assert len(_chunks(stream.getvalue())) == 3  # 2 + 2 + 1 messages of 91 bytes each


def test_verbatim_chunks_keep_their_bytes_and_channel_ids(tmp_path):
    source = tmp_path / "a.mcap"
    with open(source, "wb") as stream:
        w, schema = _writer(stream)
        keep, drop = w.add_channel("/keep", "cdr", schema, {}), w.add_channel("/drop", "cdr", schema, {})
        for t in range(4):
            w.add_message(keep, log_time=t, publish_time=t, sequence=t, data=b"k%d" % t, lane="keep")
            w.add_message(drop, log_time=t, publish_time=t, sequence=t, data=b"d%d" % t, lane="drop")
        w.finish()
    out = io.BytesIO()
    w2, schema2 = _writer(out)
    w2.add_channel("/keep", "cdr", schema2, {}, channel_id=keep)
    new = w2.add_channel("/new", "cdr", schema2, {})
    assert new not in (keep,)
    copied = []
    for chunk in iter_chunks(source):
        if chunk.channel_ids == {keep}:
            opened = chunk.open(validate_crc=True)
            assert opened.only_messages
            w2.add_chunk(VerbatimChunk(chunk.chunk, opened.index()))
            copied.append(chunk.chunk)
            w2.add_message(
                new, log_time=opened.messages[0].log_time_ns, publish_time=0, sequence=0, data=b"n"
            )
    w2.finish()
    data = out.getvalue()
    assert len(copied) == 4
    written = _chunks(data)
    assert [c.data for c in written if c.data in {x.data for x in copied}] == [c.data for c in copied]
    got = _messages(data, seeking=True)
    assert [m for m in got if m[0] == "/keep"] == [("/keep", t, b"k%d" % t) for t in range(4)]
    assert [m for m in got if m[0] == "/new"] == [("/new", t, b"n") for t in range(4)]
    assert _messages(data, seeking=False) == got
    counts = SeekingReader(io.BytesIO(data)).get_summary().statistics.channel_message_counts
    assert counts == {keep: 4, new: 4}


def test_a_chunk_of_undeclared_channels_and_taken_ids_are_refused():
    w, schema = _writer(io.BytesIO())
    first = w.add_channel("/a", "cdr", schema, {})
    with pytest.raises(ValueError, match="taken"):
        w.add_channel("/b", "cdr", schema, {}, channel_id=first)
    with pytest.raises(ValueError, match="schema id 9"):
        w.add_channel("/c", "cdr", 9, {})
    chunk = Chunk(
        compression="",
        data=b"",
        message_start_time=0,
        message_end_time=0,
        uncompressed_crc=0,
        uncompressed_size=0,
    )
    with pytest.raises(ValueError, match=r"\[7\]"):
        w.add_chunk(VerbatimChunk(chunk, {7: [(0, 0)]}))
